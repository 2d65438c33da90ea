"""bench_planner's interleaved timing: every variant plans every scene, in turn, inside its own context."""

import contextlib

import numpy as np

from bench.bench_planner import QUALITY, time_interleaved
from models.planning.types import PlanningError

CALLS = []


class FakePlanner:
    def __init__(self, name, fail=False):
        self.name, self.fail = name, fail

    def plan(self, depth, K, top_k=None):
        CALLS.append((self.name, int(depth[0, 0]), INSIDE[:]))
        if self.fail:
            raise PlanningError("no grasp")
        return type("G", (), {"quality": np.array([0.5]), "__len__": lambda self: 1})()


INSIDE = []


@contextlib.contextmanager
def marked():
    INSIDE.append("ctx")
    try:
        yield
    finally:
        INSIDE.pop()


def test_variants_alternate_scene_by_scene_each_in_its_own_context():
    CALLS.clear()
    data = [(np.full((2, 2), i), np.eye(3)) for i in range(3)]
    ts = time_interleaved({"a": FakePlanner("a"), "b": (FakePlanner("b", fail=True), marked)}, data, repeats=2)
    assert [c[:2] for c in CALLS[:2]] == [("a", 0), ("b", 0)]  # one warm-up call each
    timed = CALLS[2:]
    assert [c[0] for c in timed] == ["a", "b", "b", "a"] * 3  # the order reversed on every other scene
    assert [c[1] for c in timed] == [0, 0, 1, 1, 2, 2] * 2  # every scene of every repeat, by both
    assert all(c[2] == (["ctx"] if c[0] == "b" else []) for c in CALLS)  # the context around b's calls only
    assert len(ts["a"]) == len(ts["b"]) == 6 and np.all(ts["a"] >= 0)
    assert QUALITY[id(ts["a"])] == [0.5] * 6 and np.isnan(QUALITY[id(ts["b"])]).all()  # no grasp: NaN, still a call
