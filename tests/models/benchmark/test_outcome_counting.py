"""Every trial outcome reason counted by the clutter and single-object benchmarks, from the trial to the report.

Both benchmarks run through ``evaluate`` (real configs, objects, scene loop, summary, report.json, report.md, plot);
only the pybullet trial is scripted: a world returning a :class:`TrialResult` with a chosen reason and the ``lifted``
flag the real trial (dataset_gen/sim/trial.py) sets for it. Each policy plays one outcome, so each report row is one
reason's count under graspq's criterion (``gsr`` / ``success_rate``: only SUCCESS) and VGN's (``gsr_vgn`` /
``success_rate_vgn``: the lift check passed), under both protocols.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig
from dataset_gen.sim.config import FailureReason, PhysicsError, TrialResult
from dataset_gen.sim.scene import SceneObject
from models.benchmark import clutter, policy_eval
from models.benchmark.clutter import ClutterGrasp
from models.benchmark.policy_eval import Choice
from models.benchmark.protocols import STRESS_GRIP_FORCE
from models.planning.types import PlanningError
from tests.models.benchmark.test_clutter import FakeScene

R = FailureReason


@dataclass(frozen=True)
class Outcome:
    """One scripted attempt: the policy's name in the report, the trial's reason and lifted flag.

    ``reason`` None: no trial result (``EXEC_ERROR``: the simulator refuses the trial; ``NO_PLAN``: no grasp).
    """

    name: str
    reason: FailureReason | None
    lifted: bool

    @property
    def recorded(self) -> str:
        """The reason the benchmark records."""
        return self.name if self.reason is None else self.reason.name


OK = Outcome("SUCCESS", R.SUCCESS, True)
TRIAL_OUTCOMES = (
    OK,
    Outcome("APPROACH_COLLISION", R.APPROACH_COLLISION, False),  # before closing
    Outcome("NO_CONTACT", R.NO_CONTACT, False),  # after closing, before the lift
    Outcome("SLIPPED_LIFT", R.SLIPPED_LIFT, False),  # the lift check itself failed
    Outcome("DROPPED_SHAKE", R.DROPPED_SHAKE, True),  # lost after the lift check passed
    Outcome("UNSTABLE", R.UNSTABLE, False),  # blew up settling or closing
    Outcome("UNSTABLE_IN_SHAKE", R.UNSTABLE, True),  # blew up in the shake, after the lift check
    Outcome("MOVED_IN_HAND", R.MOVED_IN_HAND, True),  # held at the end, moved beyond max_hand_motion
    Outcome("EXEC_ERROR", None, False),
)
NO_PLAN = Outcome("NO_PLAN", None, False)

BOX = ObjectSetConfig(sources=(ObjectSourceConfig(kind="primitive", shape="box", size=(0.03,) * 3),))


def _md_row(md: str, name: str) -> list[str]:
    """The cells of ``name``'s row of a report.md table."""
    line = next(x for x in md.splitlines() if x.startswith(f"| {name} |"))
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_the_script_covers_every_trial_outcome_reason():
    """A reason added to FailureReason must be added here too (with the lifted flag its trial sets)."""
    assert {o.reason for o in TRIAL_OUTCOMES} - {None} == set(FailureReason)


class ScriptedTrials:
    """The trial world of both benchmarks, scripted: each trial returns the outcome its policy queued with the grasp.

    Stands in for ``PhysicsWorld(physics, gripper)`` (:meth:`world`); records the physics and execution noise the
    benchmark handed it.
    """

    def __init__(self) -> None:
        self.queue: list[Outcome] = []
        self.physics = []
        self.rngs = []

    def world(self, physics, gripper):
        self.physics.append(physics)
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def close(self):
        pass

    def run_trial(self, obj, T_obj_grasp, width=None, *, T_table_obj=None, rng=None, neighbours=None,
                  obstacles=None):
        self.rngs.append(rng)
        self.last_poses = [T_table_obj] + [T for _, T in neighbours or ()]
        o = self.queue.pop(0)
        if o.reason is None:
            raise PhysicsError("scripted: the simulator refuses this trial")
        return TrialResult(success=o.reason == R.SUCCESS, reason=o.reason,
                           held=o.reason in (R.SUCCESS, R.MOVED_IN_HAND), lifted=o.lifted)


# ------------------------------------------------------------------------------------ clutter


class PileScene(FakeScene):
    """:class:`FakeScene` as ``run_benchmark`` builds it (``ClutterScene(physics, gripper, layout)``): each round's
    objects at rest where they were generated."""

    def __init__(self, physics, gripper, layout):
        super().__init__()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def generate(self, kind, objects, rng):
        self.load([SceneObject(u, o, np.eye(4)) for u, o in enumerate(objects)])


def _clutter_policy(trials: ScriptedTrials, first: Outcome):
    """Round 0: grasps ending ``first`` (until the round ends); round 1: a grasp that succeeds."""

    def policy(depth, K, mask, info):
        trials.queue.append(first if info.round == 0 else OK)
        return ClutterGrasp(T_world_grasp=np.eye(4), width=0.04, target_uid=min(u for u, _, _ in info.objects))

    return policy


# policy: (successes, attempts, lifted) over two rounds of one object. Round 0 repeats the outcome: a success clears
# the table in one attempt, a failure ends the round after two in a row; round 1 succeeds in one attempt.
CLUTTER_COUNTS = {
    "SUCCESS": (2, 2, 2),
    "APPROACH_COLLISION": (1, 3, 1),
    "NO_CONTACT": (1, 3, 1),
    "SLIPPED_LIFT": (1, 3, 1),
    "DROPPED_SHAKE": (1, 3, 3),
    "UNSTABLE": (1, 3, 1),
    "UNSTABLE_IN_SHAKE": (1, 3, 3),
    "MOVED_IN_HAND": (1, 3, 3),
    "EXEC_ERROR": (1, 3, 1),
}


@pytest.mark.parametrize("protocol, grip_force", [("headline", 20.0), ("stress", STRESS_GRIP_FORCE)])
def test_clutter_report_counts_every_outcome_under_both_criteria(protocol, grip_force, tmp_path, monkeypatch):
    assert set(CLUTTER_COUNTS) == {o.name for o in TRIAL_OUTCOMES}
    trials = ScriptedTrials()
    policies = {o.name: _clutter_policy(trials, o) for o in TRIAL_OUTCOMES}
    monkeypatch.setattr(clutter, "build_policies", lambda cfg: (policies, {}))
    monkeypatch.setattr(clutter, "ClutterScene", PileScene)
    monkeypatch.setattr(clutter, "PhysicsWorld", trials.world)
    cfg = clutter.Config(out=str(tmp_path), objects=BOX, rounds=2, objects_per_round=1, protocol=protocol,
                         bootstrap=50)
    clutter.evaluate(cfg)
    assert trials.queue == [] and [p.grip_force for p in trials.physics] == [grip_force]
    report = json.loads((tmp_path / "report.json").read_text())
    md = (tmp_path / "report.md").read_text()
    assert report["protocol"]["name"] == protocol and list(report["policies"]) == list(CLUTTER_COUNTS)
    for o in TRIAL_OUTCOMES:
        s = report["policies"][o.name]
        k, n, up = CLUTTER_COUNTS[o.name]
        assert (s["successes"], s["attempts"], s["lifted"], s["placed"], s["rounds"]) == (k, n, up, 2, 2), o.name
        assert s["gsr"] == pytest.approx(k / n) and s["gsr_vgn"] == pytest.approx(up / n), o.name
        assert s["dr"] == pytest.approx(k / 2), o.name
        if o is OK:
            assert (s["outcomes"], s["ends"]) == ({"SUCCESS": 2}, {"clear": 2})
            assert f"- {o.name}: SUCCESS 2" in md
        else:
            assert s["outcomes"] == dict(sorted({o.recorded: 2, "SUCCESS": 1}.items())), o.name
            assert s["ends"] == {"clear": 1, "failures": 1}, o.name
            assert f"- {o.name}: " + ", ".join(f"{r} {c}" for r, c in s["outcomes"].items()) in md
        cells = _md_row(md, o.name)  # policy, GSR, CI, GSR (VGN), CI, DR, CI, attempts, ...
        assert [cells[i] for i in (1, 3, 5, 7)] == [f"{100 * k / n:.1f}%", f"{100 * up / n:.1f}%",
                                                    f"{100 * k / 2:.1f}%", str(n)], o.name
        row0 = next(r for r in report["round_rows"] if r["policy"] == o.name and r["round"] == 0)
        assert row0["lifted"] == [o.lifted] * len(row0["reasons"]), o.name


# ------------------------------------------------------------------------------------ single objects


def _single_policy(trials: ScriptedTrials, first: Outcome):
    """Scenes 0 and 1: a grasp ending ``first`` (NO_PLAN: no grasp); scene 2: a grasp that succeeds."""
    calls = []

    def policy(scene, obj, rng):
        calls.append(scene)
        o = first if len(calls) <= 2 else OK
        if o is NO_PLAN:
            raise PlanningError("scripted: no grasp")
        trials.queue.append(o)
        return Choice(np.eye(4), 0.04, 0.5)

    return policy


# policy: (successes, successes under VGN's criterion) of three scenes (NO_PLAN: only scene 2 reaches a trial)
SINGLE_COUNTS = {
    "SUCCESS": (3, 3),
    "APPROACH_COLLISION": (1, 1),
    "NO_CONTACT": (1, 1),
    "SLIPPED_LIFT": (1, 1),
    "DROPPED_SHAKE": (1, 3),
    "UNSTABLE": (1, 1),
    "UNSTABLE_IN_SHAKE": (1, 3),
    "MOVED_IN_HAND": (1, 3),
    "EXEC_ERROR": (1, 1),
    "NO_PLAN": (1, 1),
}


@pytest.mark.parametrize("protocol, grip_force, noisy", [("headline", 20.0, False),
                                                         ("stress", STRESS_GRIP_FORCE, True)])
def test_policy_report_counts_every_outcome_under_both_criteria(protocol, grip_force, noisy, tmp_path,
                                                                monkeypatch):
    outcomes = TRIAL_OUTCOMES + (NO_PLAN,)
    assert set(SINGLE_COUNTS) == {o.name for o in outcomes}
    trials = ScriptedTrials()
    policies = {o.name: _single_policy(trials, o) for o in outcomes}
    monkeypatch.setattr(policy_eval, "_build_policies", lambda cfg, gripper: policies)
    monkeypatch.setattr(policy_eval, "PhysicsWorld", trials.world)
    cfg = policy_eval.Config(out=str(tmp_path), objects=BOX, split="all", policies=("random",), trials=3,
                             protocol=protocol)
    policy_eval.evaluate(cfg)
    assert trials.queue == [] and [p.grip_force for p in trials.physics] == [grip_force]
    assert len(trials.rngs) == 3 * len(TRIAL_OUTCOMES) + 1 and {r is not None for r in trials.rngs} == {noisy}
    report = json.loads((tmp_path / "report.json").read_text())
    md = (tmp_path / "report.md").read_text()
    assert report["protocol"]["name"] == protocol and list(report["summary"]) == list(SINGLE_COUNTS)
    for o in outcomes:
        s = report["summary"][o.name]
        k, k_vgn = SINGLE_COUNTS[o.name]
        assert (s["trials"], s["successes"], s["successes_vgn"]) == (3, k, k_vgn), o.name
        assert s["success_rate"] == pytest.approx(k / 3) and s["success_rate_vgn"] == pytest.approx(k_vgn / 3)
        failures = {} if o is OK else {o.recorded: 2}
        assert s["reasons"] == dict(sorted({**failures, "SUCCESS": 3 - sum(failures.values())}.items())), o.name
        cells = _md_row(md, o.name)  # policy, success, CI, success (VGN), trials, p50, p95, failures
        assert [cells[i] for i in (1, 3, 4, 7)] == [f"{100 * k / 3:.1f}%", f"{100 * k_vgn / 3:.1f}%", "3",
                                                    ", ".join(f"{r} {c}" for r, c in failures.items()) or "-"]
        rows = [r for r in report["trials"] if r["policy"] == o.name]
        assert [(r["reason"], r["success"], r["lifted"]) for r in rows[:2]] == [(o.recorded, o is OK, o.lifted)] * 2
