"""benchmarks/planner_throughput.py: its flags, and its floor part at a tiny size."""

from __future__ import annotations

import pytest

from benchmarks import planner_throughput


@pytest.mark.parametrize("argv, flag", [
    (["--floor-seeds", "0"], "--floor-seeds"), (["--floor-simulations", "0"],
                                                 "--floor-simulations"),
    (["--floor-only", "--profile-only"], "--profile-only"), (["--seeds", "0"], "--seeds"),
])
def test_bad_flags_are_one_line(argv, flag, capsys):
  with pytest.raises(SystemExit):
    planner_throughput.parse_args(argv)
  assert flag in capsys.readouterr().err.strip().splitlines()[-1]


@pytest.mark.slow  # compiles both planners on 8x8
def test_floor_times_a_move_of_each_planner():
  args = planner_throughput.parse_args(["--floor-simulations", "2", "--floor-seeds", "2",
                                        "--floor-moves", "1"])
  rows = planner_throughput.floor_rows(args)
  assert [(r["agent"], r["simulations"]) for r in rows] == [("mcts_with_policy", 2),
                                                              ("thts dp_uct", 2)]
  assert all(r["s_per_move"] > 0 and r["seeds"] == 2 for r in rows)
