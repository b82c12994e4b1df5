"""The study scripts: `python -m experiments.<name>` (see each module's docstring)."""
