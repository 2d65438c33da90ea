"""How much a better ranker could buy: ``python eval.py --config configs/eval/candidate_ceiling.yaml``.

The closed-loop benchmark (:mod:`models.benchmark.policy_eval`) executes each policy's best-scored grasp once.
This diagnosis renders the SAME scenes (the benchmark config named by ``benchmark``, same seeds), asks each
image policy for its ``top_k`` candidates (the planner's own ranking, distinct grasps), and executes every
candidate ``selection_trials`` times and, with fresh noise, ``measure_trials`` times in the benchmark's protocol.
Per policy and per ``k`` in ``ks`` it reports, averaged over scenes (a scene with no plan counts 0):

* ``reranked``: the measured success rate of the candidate a *perfect re-ranker* among the first ``k`` would pick,
  i.e. the one with the most selection successes (ties: the planner's order). Selection and measurement use
  different draws, so the winner's luck does not inflate it: this is what the best possible evaluator could reach
  with this planner's candidates;
* ``hindsight``: the best measured rate among the first ``k`` (an optimistic bound: it selects on the measurement);
* ``top1``: the measured rate of the planner's own first candidate (k = 1 of both), beside ``pick_success``, the
  benchmark's single execution of that grasp (the benchmark's figure, same draw);
* ``any_robust``: the share of scenes with a candidate whose measured rate is at least ``robust_rate``;
* ``measured_reasons``: the outcomes (``TrialResult`` reasons) of every measurement execution, counted.

The policy ``oracle`` is read as the *mesh pool*: ``top_k`` grasps drawn at random (unranked) from the oracle's
database of antipodal grasps on the TRUE mesh (:class:`~models.benchmark.clutter_oracle.GraspDatabaseOracle`),
those clear of the table at the scene's pose. Its ``hindsight`` says how often this protocol allows a robust grasp
at all, whatever the planner. Candidate draws: planner ``default_rng([seed, trial, policy_seed(name)])`` (the
benchmark's), executions ``[seed, trial, policy_seed(name), 1000 + c, i]`` (selection) and ``2000 + c`` (measure).
With the benchmark's ``perturb_execution: false`` every execution is the nominal trial (set both counts to 1: the
re-ranker then equals hindsight, "does any of the first k work").

Outputs in ``out``: ``config.yaml``, ``report.json`` (summary and every candidate's counts), ``report.md``,
``ceiling.png``.
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dataset_gen.config import ConfigError, apply_overrides, from_dict, load_yaml, save_config, to_dict
from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import ObjectSetConfig
from models.benchmark import policy_eval as pe
from models.config import DataRef
from models.planning.types import PlanningError
from models.report import json_safe, policy_seed

log = logging.getLogger(__name__)

__all__ = ["Config", "ceiling_summary", "evaluate", "markdown"]


@dataclass(frozen=True)
class Config:
    """Whole config of a candidate-ceiling report.

    Attributes:
        kind: Always "candidate_ceiling".
        out: Output folder.
        benchmark: A ``kind: policy`` config file: the scenes, camera, noise, physics protocol, planner settings
            and checkpoints (read with the same safe loader; nothing in it is evaluated).
        data: Replaces the benchmark's ``data`` when given.
        objects: Replaces the benchmark's ``objects`` when given (then ``data.root`` is cleared).
        trials: Scenes (None: the benchmark's ``trials``).
        benchmark_overrides: Dotted ``key=value`` overrides of the benchmark config, as on the command line (e.g.
            ``perturb_execution=false``, ``noise.gaussian_sigma=0``), applied after the replacements above.
        policies: Whose candidates to examine: ``vae``, ``gqcnn``, ``random`` (planners), ``oracle`` (the mesh pool).
        top_k: Candidates per scene and policy.
        selection_trials: Noisy executions per candidate that the perfect re-ranker sees.
        measure_trials: Further noisy executions per candidate that measure it.
        ks: Prefix lengths reported (each <= ``top_k``).
        robust_rate: Measured rate at which a candidate counts as robust (``any_robust``).
    """

    kind: Literal["candidate_ceiling"] = "candidate_ceiling"
    out: str = "runs/candidate_ceiling"
    benchmark: str = "configs/eval/policy_pretrained.yaml"
    data: DataRef | None = None
    objects: ObjectSetConfig | None = None
    trials: int | None = None
    benchmark_overrides: tuple[str, ...] = ()
    policies: tuple[pe.PolicyName, ...] = ("vae",)
    top_k: int = 16
    selection_trials: int = 8
    measure_trials: int = 8
    ks: tuple[int, ...] = (1, 2, 4, 8, 16)
    robust_rate: float = 0.75

    def __post_init__(self) -> None:
        if self.top_k < 1 or self.selection_trials < 1 or self.measure_trials < 1:
            raise ConfigError(f"top_k / selection_trials / measure_trials: expected >= 1, got {self.top_k} / "
                              f"{self.selection_trials} / {self.measure_trials}")
        if not self.ks or any(k < 1 or k > self.top_k for k in self.ks):
            raise ConfigError(f"ks: expected values in [1, top_k = {self.top_k}], got {list(self.ks)}")
        if not 0 < self.robust_rate <= 1:
            raise ConfigError(f"robust_rate: expected in (0, 1], got {self.robust_rate}")

    def benchmark_config(self) -> pe.Config:
        """The benchmark's config with this config's replacements (errors name the benchmark file)."""
        data = load_yaml(self.benchmark)
        if data.get("kind", "policy") != "policy":
            raise ConfigError(f"benchmark: {self.benchmark} is kind {data.get('kind')!r}, expected 'policy'")
        if self.objects is not None:
            data["objects"], data["data"] = to_dict(self.objects), {"root": None}
        if self.data is not None:
            data["data"] = to_dict(self.data)
        if self.trials is not None:
            data["trials"] = self.trials
        data["policies"] = list(self.policies)
        data = apply_overrides(data, self.benchmark_overrides)
        return from_dict(pe.Config, data, where=f"{self.benchmark} (with benchmark_overrides)")


# ---------------------------------------------------------------------------------------------
# Statistics (pure)
# ---------------------------------------------------------------------------------------------


def ceiling_summary(selected: list[np.ndarray], measured: list[np.ndarray], n_measure: int, ks: tuple[int, ...],
                    robust_rate: float) -> dict[str, Any]:
    """Ceiling figures of one policy from per-scene candidate counts.

    Args:
        selected: Per scene, (C,) selection successes of its candidates in the planner's order (C = 0: no plan).
        measured: Per scene, (C,) measurement successes of the same candidates.
        n_measure: Measurement executions per candidate.
        ks: Prefix lengths.
        robust_rate: Rate threshold of ``any_robust``.

    Returns:
        ``{"scenes", "no_plan", "top1", "any_robust", "reranked": {k: rate}, "hindsight": {k: rate}}``, rates
        averaged over scenes (a scene without candidates contributes 0).
    """
    if len(selected) != len(measured):
        raise ValueError(f"selected and measured: {len(selected)} and {len(measured)} scenes")
    n = len(selected)
    rer = {k: 0.0 for k in ks}
    hind = {k: 0.0 for k in ks}
    top1 = robust = 0.0
    for a, b in zip(selected, measured, strict=True):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float) / n_measure
        if a.shape != b.shape:
            raise ValueError(f"a scene's selected {a.shape} and measured {b.shape} counts differ in shape")
        if len(a) == 0:
            continue
        top1 += b[0]
        robust += float(b.max() >= robust_rate)
        for k in ks:
            rer[k] += b[int(np.argmax(a[:k]))]  # argmax keeps the first of equals: the planner's order
            hind[k] += b[:k].max()
    scale = 1.0 / max(n, 1)
    return {"scenes": n, "no_plan": int(sum(len(a) == 0 for a in selected)), "top1": top1 * scale,
            "any_robust": robust * scale, "reranked": {k: v * scale for k, v in rer.items()},
            "hindsight": {k: v * scale for k, v in hind.items()}}


# ---------------------------------------------------------------------------------------------
# Candidates and executions
# ---------------------------------------------------------------------------------------------


def _planner_candidates(planner: Any, scene: pe.Scene, k: int, rng: np.random.Generator,
                        use_true_mask: bool) -> list[pe.Choice]:
    g = planner.plan(scene.depth, scene.K, mask=scene.mask if use_true_mask else None, top_k=k, rng=rng)
    T_obj_cam = np.linalg.inv(scene.T_cam_obj)
    return [pe.Choice(T_obj_cam @ g.pose[c], float(g.width[c]), float(g.quality[c])) for c in range(len(g.quality))]


def _mesh_candidates(db: Any, cfg: pe.Config, gripper: GripperSpec, obj: Any, scene: pe.Scene, k: int,
                     rng: np.random.Generator) -> list[pe.Choice]:
    from models.benchmark.clutter_oracle import table_clearance

    e = db.grasps(obj)
    clear = table_clearance(scene.T_world_obj @ e.T_obj_grasp, gripper, margin=cfg.oracle.table_margin,
                            max_distance=cfg.oracle.clearance_range)
    idx = np.flatnonzero(clear >= cfg.oracle.min_clearance)
    if len(idx) == 0:
        raise PlanningError("mesh pool: no database grasp clear of the table at this pose")
    idx = np.sort(rng.choice(idx, size=min(k, len(idx)), replace=False))
    return [pe.Choice(e.T_obj_grasp[g], float(e.width[g]), float("nan")) for g in idx]


def _build_sources(cfg: Config, bcfg: pe.Config, gripper: GripperSpec) -> dict[str, Any]:
    from models.planning.planner import GraspPlanner

    out: dict[str, Any] = {}
    for name in cfg.policies:
        if name == "oracle":
            from models.benchmark.clutter_oracle import GraspDatabaseOracle

            db = GraspDatabaseOracle(bcfg.oracle, gripper, bcfg.seed, physics=bcfg.physics)
            out[name] = lambda scene, obj, rng, db=db: _mesh_candidates(db, bcfg, gripper, obj, scene, cfg.top_k, rng)
            continue
        planner = {
            "gqcnn": lambda: GraspPlanner.from_checkpoint(bcfg.gqcnn_checkpoint, config=bcfg.planner, gripper=gripper),
            "vae": lambda: GraspPlanner.from_checkpoint(bcfg.vae_checkpoint, bcfg.evaluator_checkpoint,
                                                        config=bcfg.planner, gripper=gripper),
            "random": lambda: GraspPlanner.random(gripper, bcfg.planner),
        }[name]()
        out[name] = lambda scene, obj, rng, p=planner: _planner_candidates(p, scene, cfg.top_k, rng,
                                                                                 bcfg.use_true_mask)
    return out


def evaluate(cfg: Config) -> str:
    """Run the diagnosis; writes config.yaml, report.json, report.md and ceiling.png into ``cfg.out``."""
    from dataset_gen.sim.physics import PhysicsWorld
    from models.common import set_threads

    bcfg = cfg.benchmark_config()
    set_threads(bcfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    objects, dataset_cfg = pe.load_benchmark_objects(bcfg, bcfg.gripper or GripperSpec())
    gripper = pe.benchmark_gripper(bcfg, dataset_cfg)
    sources = _build_sources(cfg, bcfg, gripper)
    log.info("candidate ceiling: %d scenes x %s, %d candidates x (%d + %d) executions", bcfg.trials,
             list(sources), cfg.top_k, cfg.selection_trials, cfg.measure_trials)
    scenes: dict[str, list[dict]] = {name: [] for name in sources}
    reasons: dict[str, Counter] = {name: Counter() for name in sources}
    world = PhysicsWorld(bcfg.physics, gripper)
    t0 = time.perf_counter()
    try:
        for t in range(bcfg.trials):
            obj_index = t % len(objects)
            obj = objects[obj_index]
            scene = pe.make_scene(obj, obj_index, bcfg, np.random.default_rng([bcfg.seed, t]))
            for name, candidates in sources.items():
                ps = policy_seed(name)
                row: dict[str, Any] = {"trial": t, "object_id": obj.id, "selected": [], "measured": [],
                                       "quality": [], "pick_success": None, "message": ""}
                try:
                    cands = candidates(scene, obj, np.random.default_rng([bcfg.seed, t, ps]))
                except PlanningError as exc:
                    row["message"] = str(exc)
                    scenes[name].append(row)
                    continue
                for c, choice in enumerate(cands):
                    for key, base, n in (("selected", 1000, cfg.selection_trials),
                                         ("measured", 2000, cfg.measure_trials)):
                        runs = [pe._execute(world, obj, scene, choice, gripper,
                                            np.random.default_rng([bcfg.seed, t, ps, base + c, i])
                                            if bcfg.perturb_execution else None) for i in range(n)]
                        row[key].append(sum(ok for ok, _, _ in runs))
                        if key == "measured":
                            reasons[name].update(reason for _, reason, _ in runs)
                    row["quality"].append(choice.quality)
                if name != "oracle" and cands:  # the benchmark's own execution of its pick (same draw)
                    exec_rng = np.random.default_rng([bcfg.seed, t, ps, 1]) if bcfg.perturb_execution else None
                    row["pick_success"] = pe._execute(world, obj, scene, cands[0], gripper, exec_rng)[0]
                scenes[name].append(row)
            if (t + 1) % 10 == 0:
                log.info("scene %d/%d (%.0f s)", t + 1, bcfg.trials, time.perf_counter() - t0)
    finally:
        world.close()
    summary = {}
    for name, rows in scenes.items():
        s = ceiling_summary([np.array(r["selected"]) for r in rows], [np.array(r["measured"]) for r in rows],
                            cfg.measure_trials, cfg.ks, cfg.robust_rate)
        picks = [bool(r["pick_success"]) for r in rows]
        s["pick_success"] = float(np.mean(picks)) if name != "oracle" else None
        s["measured_reasons"] = dict(reasons[name].most_common())
        summary[name] = s
    report = {"kind": "candidate_ceiling", "summary": summary, "objects": [o.id for o in objects],
              "wall_time_s": time.perf_counter() - t0, "config": to_dict(cfg), "benchmark_config": to_dict(bcfg),
              "scenes": scenes}
    (out / "report.json").write_text(json.dumps(json_safe(report), indent=1) + "\n")
    (out / "report.md").write_text(markdown(report))
    from models.benchmark.plots import plot_ceiling

    plot_ceiling(summary, cfg.ks, out / "ceiling.png")
    return str(out)


def markdown(report: dict) -> str:
    """The report's summary as a Markdown table per policy."""
    cfg = report["config"]
    kind = "noisy" if report["benchmark_config"]["perturb_execution"] else "nominal"
    lines = [f"# Candidate ceiling ({cfg['benchmark']}, {cfg['top_k']} candidates, {cfg['selection_trials']} + "
             f"{cfg['measure_trials']} {kind} executions each)", ""]
    for name, s in report["summary"].items():
        pick = "" if s["pick_success"] is None else f", the benchmark's pick {100 * s['pick_success']:.1f}%"
        lines += [f"## {'mesh pool (oracle database, true mesh, unranked)' if name == 'oracle' else name}", "",
                  f"{s['scenes']} scenes ({s['no_plan']} without candidates): first candidate {100 * s['top1']:.1f}%"
                  f"{pick}; a candidate with a measured rate >= {cfg['robust_rate']} in "
                  f"{100 * s['any_robust']:.1f}% of the scenes.", "",
                  "| k | perfect re-ranker of the first k (measured) | best measured of the first k (hindsight) |",
                  "|---|---|---|"]
        lines += [f"| {k} | {100 * s['reranked'][k]:.1f}% | {100 * s['hindsight'][k]:.1f}% |" for k in s["reranked"]]
        total = sum(s["measured_reasons"].values())
        lines += ["", "Outcomes of the measurement executions: " + ", ".join(
            f"{r} {100 * n / total:.1f}%" for r, n in s["measured_reasons"].items()) + "." if total else ""]
        lines.append("")
    return "\n".join(lines)
