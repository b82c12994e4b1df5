"""lakejax's private modules: the run stack's parts that only lakejax itself (and its tests) use.

Nothing outside `lakejax/` imports from here; `tests/test_layers.py` checks it.
"""
