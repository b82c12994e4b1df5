"""Runs every study's default in turn into `results/<study>/`, then regenerates the pages.

Each study runs as `python -m experiments.<study> --out results/<study>`. Every study resumes
from its own checkpoints (`results/<study>/checkpoints/`), so a killed `make results` continues
where it stopped: finished studies take seconds, a half-run one runs only what is missing.
Before it starts it prints the expected total time, read from the wall times recorded on the
pages (`docs/experiments/<study>.md`, made by a default run); a study whose page has no default
run's wall time is named as unknown. After the last study it regenerates the pages, the index,
`docs/findings.md` and the README's findings (`docs/build_experiment_pages.py`).

Examples:
  python docs/results.py                     # make results
  python docs/results.py --dry-run           # the plan and the expected time only
  python docs/results.py paper ablate_c      # these studies only, then the pages
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import build_experiment_pages as pages_lib  # noqa: E402  (beside this file, not a package)

STUDIES = ("paper", "ablate_c", "ablate_simulations", "epsilon_schedules", "exploration",
           "planners", "random_maps", "thts")


def available(studies=STUDIES) -> list[str]:
  """The studies whose script exists (`experiments/<study>.py`), in order."""
  return [s for s in studies if os.path.exists(os.path.join(ROOT, "experiments", f"{s}.py"))]


def expected_seconds(study: str, pages: str) -> float | None:
  """The wall time of the default run recorded on the study's page, or None."""
  path = os.path.join(pages, f"{study}.md")
  fields = pages_lib.read_page_line(path) if os.path.exists(path) else None
  if not fields or fields.get("preset") != "default":
    return None
  return fields.get("wall_s")


def plan(studies: list[str], pages: str) -> str:
  """The lines printed before the run: each study's expected time and the total."""
  times = {s: expected_seconds(s, pages) for s in studies}
  known = [t for t in times.values() if t is not None]
  unknown = [s for s, t in times.items() if t is None]
  unknown_text = "unknown (no default run on its page)"
  lines = [f"  {s}: {pages_lib.format_seconds(t) if t is not None else unknown_text}"
           for s, t in times.items()]
  total = f"expected total: {pages_lib.format_seconds(sum(known)) if known else 'unknown'}"
  if known and unknown:
    total += f" plus {', '.join(unknown)} (unknown)"
  return "\n".join([f"make results: {len(studies)} studies, each resumed from its checkpoints",
                    *lines, total + " (less where checkpoints are already on disk)"])


def command(study: str) -> list[str]:
  return [sys.executable, "-m", f"experiments.{study}", "--out", f"results/{study}"]


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("studies", nargs="*", help=f"studies to run (default: {', '.join(STUDIES)}, "
                      "those whose script exists)")
  parser.add_argument("--dry-run", action="store_true", help="print the plan and stop")
  parser.add_argument("--no-pages", action="store_true", help="do not regenerate the pages")
  args = parser.parse_args(argv)
  studies = available(args.studies or STUDIES)
  unknown = sorted(set(args.studies) - set(studies))
  if unknown:
    parser.error(f"no experiments/<study>.py for {', '.join(unknown)}")
  pages = os.path.join(ROOT, "docs", "experiments")
  print(plan(studies, pages), flush=True)
  if args.dry_run:
    return 0
  env = {**os.environ, "PYTHONPATH": os.pathsep.join(
      [ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
  took = {}
  for study in studies:
    print(f"\n== {study}: {' '.join(['python'] + command(study)[1:])}", flush=True)
    start = time.perf_counter()
    try:
      code = subprocess.run(command(study), cwd=ROOT, env=env).returncode
    except KeyboardInterrupt:  # the study saw the Ctrl-C too and kept its checkpoints
      code = 130
    if code:
      # The study printed its own error; what was run is in results/<study>/checkpoints/.
      print(f"error: {study} stopped (exit status {code}); `make results` again resumes it "
            "from its checkpoints", file=sys.stderr, flush=True)
      return code
    took[study] = time.perf_counter() - start
    print(f"== {study}: {pages_lib.format_seconds(took[study])}", flush=True)
  print("\n" + ", ".join(f"{s} {pages_lib.format_seconds(t)}" for s, t in took.items())
        + f"; in all {pages_lib.format_seconds(sum(took.values()))}", flush=True)
  if not args.no_pages:
    pages_lib.main([])
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
