"""Runs an experiment script's study in-process, as its `if __name__ == "__main__"` line does.

A script is its config class (the one `study.Launch` subclass it defines), `make_study`, an
optional `analyse` and `PRESETS`; `run(script, argv)` calls `study.main` with them.
"""

from __future__ import annotations

import inspect

from lakejax import study


def config_class(script):
  """The script's config: the `study.Launch` subclass defined in it."""
  return next(v for v in vars(script).values() if inspect.isclass(v) and issubclass(v, study.Launch)
              and v is not study.Launch and v.__module__ == script.__name__)


def run(script, argv) -> study.StudyResult:
  return study.main(config_class(script), script.make_study,
                    analyse=getattr(script, "analyse", None),
                    presets=getattr(script, "PRESETS", None), description=script.__doc__,
                    argv=list(argv))
