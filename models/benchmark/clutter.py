"""Clutter-removal benchmark, VGN / GIGA protocol (``eval.py --config configs/eval/clutter.yaml``, kind ``clutter``).

Closed-loop benchmark stage: rounds of ``objects_per_round`` objects piled or packed on a table, or dropped into a
bin or a tray whose walls stay (:mod:`dataset_gen.sim.scene`, docs/scenes.md; the walls are static obstacles of
every trial). Each step renders one depth image (the dataset's camera model and noise), asks the
policy for a grasp, and executes it in the pybullet check (:class:`dataset_gen.sim.world.PhysicsWorld`, table mode)
with every other object present: the approach touching a neighbour is a failure (``APPROACH_COLLISION``), the
neighbours move with the physics, and a lifted object is removed. A round ends when the table is clear, the policy
returns no grasp, or ``max_consecutive_failures`` (2) grasps in a row fail.

Every policy sees the same rounds: the same objects, the same settled initial scene and the same camera draws per
step. Metrics per policy: grasp success rate GSR = successes / attempts and declutter rate DR = objects removed by
grasps / objects placed, both pooled over rounds with percentile-bootstrap intervals over rounds, and planning time
p50 / p95. Policies (callables ``(depth, K, mask or None, SceneInfo) -> ClutterGrasp | None``):

``gqcnn``   the planar GQ-CNN planner (:class:`models.planning.planner.GraspPlanner`, ``checkpoints.gqcnn``);
``vae``     the 6-DoF VAE + evaluator planner (``checkpoints.vae`` and ``checkpoints.evaluator``);
``random``  a uniformly random antipodal image grasp;
``oracle``  the grasp-database oracle (:mod:`models.benchmark.clutter_oracle`): true objects, poses and walls.

A learned policy without its checkpoint(s) is skipped with a logged note (recorded in the report). Outputs in
``out``: ``report.json``, ``report.md`` and ``clutter.png``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dataset_gen.analytic.collision import surface_points
from dataset_gen.config import ConfigError, to_dict
from dataset_gen.gripper import GripperError, GripperSpec
from dataset_gen.objects import (
    GraspableObject,
    ObjectLoadError,
    ObjectSetConfig,
    ObjectSourceConfig,
    enumerate_objects,
    load_object,
)
from dataset_gen.observe.noise import NoiseConfig
from dataset_gen.observe.viewpoints import CameraConfig
from dataset_gen.sim.config import PhysicsConfig, PhysicsError
from dataset_gen.sim.scene import ClutterScene, SceneConfig, SceneObject
from dataset_gen.sim.world import PhysicsWorld
from models.benchmark.clutter_oracle import GraspDatabaseOracle, OracleConfig
from models.benchmark.clutter_plots import plot_clutter
from models.benchmark.clutter_policy import ClutterGrasp, Policy, SceneInfo
from models.benchmark.protocols import CLUTTER_PROTOCOLS, BenchmarkProtocol, ProtocolName, check_protocol
from models.common import set_threads
from models.planning.depth_scale import DepthScaleConfig, expected_table_plane, support_depth_scale
from models.planning.planner import GraspPlanner, PlannerConfig
from models.planning.types import PlanningError
from models.pretrained import PretrainedError, check_manifest, pretrained_paths
from models.report import json_safe, policy_seed

log = logging.getLogger(__name__)

__all__ = ["Config", "Checkpoints", "ClutterGrasp", "SceneInfo", "RoundRow", "Policy", "POLICY_NAMES",
           "bootstrap_ratio", "summarise", "run_round", "run_benchmark", "evaluate", "report_markdown"]

PolicyName = Literal["gqcnn", "vae", "random", "oracle"]
POLICY_NAMES: tuple[str, ...] = ("gqcnn", "vae", "random", "oracle")

HELD_OUT = ObjectSetConfig(name="random_urdfs_held_out",
                           sources=(ObjectSourceConfig(kind="random_urdfs", range=(850, 1000)),), skip_bad=True)


@dataclass(frozen=True)
class Checkpoints:
    """Checkpoint files of the learned policies (null: the shipped ``pretrained/`` file, and the policy is skipped
    when that is missing too)."""

    gqcnn: str | None = None
    vae: str | None = None
    evaluator: str | None = None


@dataclass(frozen=True)
class Config:
    """The whole clutter benchmark config (``configs/eval/clutter.yaml``).

    Attributes:
        kind: Always "clutter".
        out: Output folder.
        scene: "packed", "pile", "bin" or "tray" (VGN's pile with its box kept; docs/scenes.md).
        rounds: Rounds per policy (VGN / GIGA: 100).
        objects_per_round: Objects drawn per round (VGN / GIGA: 5).
        objects: The object set rounds draw from (the dataset config's schema; default the held-out
            random_urdfs 850-999). Every object of the set is a candidate (its split is not applied).
        policies: Which policies to run, in this order.
        checkpoints: Learned policies' checkpoints.
        seed: Seed of the rounds (objects, scenes, views, noise) and of every policy's draws.
        gripper: The gripper.
        camera: Intrinsics and view sphere (the view looks at the workspace centre).
        protocol: The named protocol (:mod:`models.benchmark.protocols`): "headline" (the anchors': the gripper's
            working force, 20 N for the panda, nominal execution, GIGA's dex depth noise) or "stress" (5 N, clean
            depth: the benchmark before the switch). It sets the trials' grip force and, unless ``noise`` is given,
            the depth noise.
        noise: Depth noise of the renders (null: the protocol's).
        physics: The trials' physics (table mode); its ``grip_force`` is the protocol's and may not be set here.
        layout: How scenes are built (workspace, pile box, packing, settling).
        planner: Settings of the image policies.
        oracle: The grasp-database oracle.
        use_true_mask: Give the image policies the rendered mask of all objects (else they segment themselves).
        depth_scale: The image policies' depth-scale calibration against the known table (off by default;
            ``configs/eval/clutter.yaml`` turns it on: :mod:`models.planning.depth_scale`).
        max_consecutive_failures: A round ends after this many failed grasps in a row (VGN: 2).
        max_steps: Safety bound on the steps of a round (0: ``2 * objects_per_round + 2``).
        confidence: Level of the bootstrap intervals.
        bootstrap: Bootstrap resamples of the rounds.
        threads: torch threads.
    """

    kind: Literal["clutter"] = "clutter"
    out: str = "runs/eval_clutter"
    scene: Literal["packed", "pile", "bin", "tray"] = "packed"
    rounds: int = 100
    objects_per_round: int = 5
    objects: ObjectSetConfig = HELD_OUT
    policies: tuple[PolicyName, ...] = ("gqcnn", "vae", "random", "oracle")
    checkpoints: Checkpoints = field(default_factory=Checkpoints)
    seed: int = 0
    gripper: GripperSpec = field(default_factory=GripperSpec)
    camera: CameraConfig = field(default_factory=CameraConfig)
    protocol: ProtocolName = "headline"
    noise: NoiseConfig | None = None
    physics: PhysicsConfig = field(default_factory=lambda: PhysicsConfig(mode="table"))
    layout: SceneConfig = field(default_factory=SceneConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    oracle: OracleConfig = field(default_factory=OracleConfig)
    use_true_mask: bool = False
    depth_scale: DepthScaleConfig = field(default_factory=DepthScaleConfig)
    max_consecutive_failures: int = 2
    max_steps: int = 0
    confidence: float = 0.95
    bootstrap: int = 2000
    threads: int = 1

    def __post_init__(self) -> None:
        if self.physics.mode != "table":
            raise ConfigError(f"physics.mode: the clutter benchmark runs in table mode, got {self.physics.mode!r}")
        check_protocol(self.protocol, CLUTTER_PROTOCOLS, self.physics)
        for name in ("rounds", "objects_per_round", "max_consecutive_failures", "bootstrap"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: expected >= 1, got {getattr(self, name)}")
        if self.max_steps < 0:
            raise ConfigError(f"max_steps: expected >= 0, got {self.max_steps}")
        if not self.policies or len(set(self.policies)) != len(self.policies):
            raise ConfigError(f"policies: expected distinct names from {list(POLICY_NAMES)}, got {self.policies}")
        if not 0 < self.confidence < 1:
            raise ConfigError(f"confidence: expected in (0, 1), got {self.confidence}")

    @property
    def step_limit(self) -> int:
        return self.max_steps or 2 * self.objects_per_round + 2

    @property
    def named_protocol(self) -> BenchmarkProtocol:
        return CLUTTER_PROTOCOLS[self.protocol]

    @property
    def trial_physics(self) -> PhysicsConfig:
        """The physics every trial runs: ``physics`` with the protocol's grip force."""
        return self.named_protocol.physics(self.physics, self.gripper)

    @property
    def depth_noise(self) -> NoiseConfig:
        """The renders' depth noise: ``noise``, else the protocol's."""
        return self.named_protocol.depth_noise if self.noise is None else self.noise


# ---------------------------------------------------------------------------------------------
# The policy interface
# ---------------------------------------------------------------------------------------------





class ImagePolicy:
    """A :class:`GraspPlanner` as a clutter policy (its best grasp; None on ``PlanningError``).

    With ``depth_scale.enabled`` each image is first rescaled so that its table plane lies where the calibrated
    camera (``SceneInfo.T_world_cam``) and the known table (z = 0) say it is (:mod:`models.planning.depth_scale`):
    what a robot cell knows of its own table.
    """

    def __init__(self, planner: Any, depth_scale: DepthScaleConfig | None = None) -> None:
        self.planner = planner
        self.depth_scale = depth_scale or DepthScaleConfig()
        self.last_error = ""

    def __call__(self, depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None, info: SceneInfo):
        if self.depth_scale.enabled:  # its own draws: the planner's stay those of an uncalibrated run
            s = support_depth_scale(depth, K, expected_table_plane(info.T_world_cam),
                                    np.random.default_rng([info.round, info.step, 4096]), self.depth_scale)
            depth = depth * np.float32(s)
        try:
            g = self.planner.plan(depth, K, mask=mask, top_k=1, rng=info.rng)
        except PlanningError as exc:
            self.last_error = str(exc)
            return None
        return ClutterGrasp(T_world_grasp=info.T_world_cam @ g.pose[0], width=float(g.width[0]),
                            quality=float(g.quality[0]))


def build_policies(cfg: Config) -> tuple[dict[str, Policy], dict[str, str]]:
    """The configured policies, and a note per skipped one (learned policies without checkpoints)."""
    shipped = {k: str(p) for k, p in pretrained_paths().items() if p.is_file()}
    ck = Checkpoints(**{k: getattr(cfg.checkpoints, k) or shipped.get(k) for k in ("gqcnn", "vae", "evaluator")})
    for kind, path in shipped.items():  # the shipped files stand in: they must be the ones their manifest records
        if not getattr(cfg.checkpoints, kind) and {"evaluator": "vae"}.get(kind, kind) in cfg.policies:
            try:
                check_manifest(path)
            except PretrainedError as exc:
                raise ConfigError(f"checkpoints.{kind}: {exc}") from None
    policies, skipped = {}, {}
    for name in cfg.policies:
        try:
            if name == "gqcnn":
                if not ck.gqcnn:
                    skipped[name] = "no checkpoints.gqcnn given and no pretrained/gqcnn.ckpt"
                    continue
                policies[name] = ImagePolicy(GraspPlanner.from_checkpoint(ck.gqcnn, config=cfg.planner,
                                                                          gripper=cfg.gripper), cfg.depth_scale)
            elif name == "vae":
                if not (ck.vae and ck.evaluator):
                    skipped[name] = ("checkpoints.vae and checkpoints.evaluator are both needed (or "
                                     "pretrained/vae.ckpt and evaluator.ckpt)")
                    continue
                policies[name] = ImagePolicy(GraspPlanner.from_checkpoint(ck.vae, ck.evaluator, config=cfg.planner,
                                                                          gripper=cfg.gripper), cfg.depth_scale)
            elif name == "random":
                policies[name] = ImagePolicy(GraspPlanner.random(cfg.gripper, cfg.planner), cfg.depth_scale)
            else:
                policies[name] = GraspDatabaseOracle(cfg.oracle, cfg.gripper, cfg.seed, physics=cfg.trial_physics)
        except PlanningError as exc:
            raise ConfigError(f"checkpoints.{name}: {exc}") from None
    for name, why in skipped.items():
        log.info("clutter benchmark: policy %r skipped: %s", name, why)
    return policies, skipped


# ---------------------------------------------------------------------------------------------
# Statistics (pure)
# ---------------------------------------------------------------------------------------------


def bootstrap_ratio(num: Sequence[float], den: Sequence[float], *, confidence: float = 0.95, resamples: int = 2000,
                    rng: np.random.Generator | None = None) -> tuple[float, list[float]]:
    """Pooled ratio sum(num) / sum(den) over rounds and its percentile-bootstrap interval over rounds.

    Args:
        num: (R,) per-round numerators (e.g. successes).
        den: (R,) per-round denominators (e.g. attempts).
        confidence: Interval level.
        resamples: Bootstrap resamples.
        rng: Generator of the resamples (default seeded 0).

    Returns:
        (ratio, [lo, hi]); NaN when the denominators sum to 0.
    """
    n, d = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if len(n) != len(d):
        raise ValueError(f"bootstrap_ratio: {len(n)} numerators but {len(d)} denominators")
    if len(d) == 0 or d.sum() <= 0:
        return math.nan, [math.nan, math.nan]
    rng = rng if rng is not None else np.random.default_rng(0)
    idx = rng.integers(0, len(d), size=(resamples, len(d)))
    dn = d[idx].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = np.where(dn > 0, n[idx].sum(axis=1) / dn, np.nan)
    a = (1.0 - confidence) / 2.0
    lo, hi = np.nanquantile(ratios, [a, 1.0 - a])
    return float(n.sum() / d.sum()), [float(lo), float(hi)]


@dataclass(frozen=True)
class RoundRow:
    """One policy's round.

    Attributes:
        round: Round index.
        policy: Policy name.
        objects: Object ids of the round (in uid order).
        placed: Objects in the settled initial scene.
        attempts: Grasps executed.
        successes: Grasps that lifted their object and held it through the shake (each removes it).
        end: Why the round ended: "clear", "no_grasp", "failures" or "max_steps".
        reasons: Outcome of each attempt (physics reason names, in order).
        lifted: Per attempt, whether it passed the lift check (VGN's success criterion, no shake;
            :attr:`TrialResult.lifted`).
        plan_times_s: Planning time of each policy call, s.
        wall_time_s: Wall time of the round (planning, physics, rendering), s.
        lost: Objects that left the workspace without being grasped.
        note: Why the policy found no grasp (its last planning error), if it said.
    """

    round: int
    policy: str
    objects: tuple[str, ...]
    placed: int
    attempts: int
    successes: int
    end: str
    reasons: tuple[str, ...]
    plan_times_s: tuple[float, ...]
    wall_time_s: float
    lost: int = 0
    note: str = ""
    lifted: tuple[bool, ...] = ()


def summarise(rows: Sequence[RoundRow], policies: Sequence[str], *, confidence: float = 0.95,
              resamples: int = 2000, seed: int = 0) -> dict[str, dict]:
    """Per policy: GSR and DR with bootstrap intervals over rounds, planning p50 / p95, ends and outcomes.

    ``gsr`` counts graspq's success (held through the lift, the shake and the hold, within the in-hand motion
    limit); ``gsr_vgn`` VGN / GIGA's (held after the lift) over the same attempts: the rounds themselves follow
    graspq's criterion (an object lost in the shake stays in the scene).
    """
    out: dict[str, dict] = {}
    for p, name in enumerate(policies):
        mine = sorted((r for r in rows if r.policy == name), key=lambda r: r.round)
        succ = [r.successes for r in mine]
        gsr, gsr_ci = bootstrap_ratio(succ, [r.attempts for r in mine], confidence=confidence, resamples=resamples,
                                      rng=np.random.default_rng([seed, 99, p, 0]))
        dr, dr_ci = bootstrap_ratio(succ, [r.placed for r in mine], confidence=confidence, resamples=resamples,
                                    rng=np.random.default_rng([seed, 99, p, 1]))
        gsr_vgn, gsr_vgn_ci = bootstrap_ratio([sum(r.lifted) for r in mine], [r.attempts for r in mine],
                                              confidence=confidence, resamples=resamples,
                                              rng=np.random.default_rng([seed, 99, p, 2]))
        times = np.array([t for r in mine for t in r.plan_times_s], dtype=float)
        out[name] = {
            "gsr": gsr, "gsr_ci": gsr_ci, "gsr_vgn": gsr_vgn, "gsr_vgn_ci": gsr_vgn_ci, "dr": dr, "dr_ci": dr_ci,
            "rounds": len(mine), "attempts": int(sum(r.attempts for r in mine)), "successes": int(sum(succ)),
            "lifted": int(sum(sum(r.lifted) for r in mine)),
            "placed": int(sum(r.placed for r in mine)), "lost": int(sum(r.lost for r in mine)),
            "plan_p50_s": float(np.percentile(times, 50)) if len(times) else math.nan,
            "plan_p95_s": float(np.percentile(times, 95)) if len(times) else math.nan,
            "round_time_s": float(np.mean([r.wall_time_s for r in mine])) if mine else math.nan,
            "ends": dict(sorted(Counter(r.end for r in mine).items())),
            "outcomes": dict(sorted(Counter(x for r in mine for x in r.reasons).items())),
        }
    return out


# ---------------------------------------------------------------------------------------------
# Rounds
# ---------------------------------------------------------------------------------------------


def _nearest(scene_objects: Sequence[SceneObject], centre: np.ndarray, points: dict[str, np.ndarray]) -> SceneObject:
    """The object whose surface points come closest to ``centre`` (world)."""
    best, best_d = scene_objects[0], math.inf
    for o in scene_objects:
        p = points[o.obj.id] @ o.T_world_obj[:3, :3].T + o.T_world_obj[:3, 3]
        d = float(np.min(np.linalg.norm(p - centre, axis=1)))
        if d < best_d:
            best, best_d = o, d
    return best


def run_round(cfg: Config, round_index: int, name: str, policy: Policy, scene: Any, world: Any,
              initial: Sequence[SceneObject], points: dict[str, np.ndarray] | None = None) -> RoundRow:
    """Play one round of ``policy`` from the settled ``initial`` scene.

    Args:
        cfg: The benchmark config.
        round_index: Round index (seeds the views and noise, shared by every policy, and the policy's draws).
        name: Policy name (for the row; with the round it seeds the policy's draws, so a policy plays the same
            rounds whichever other policies are evaluated beside it).
        policy: The policy.
        scene: A :class:`dataset_gen.sim.scene.ClutterScene` (reloaded with ``initial``).
        world: The :class:`PhysicsWorld` executing the grasps.
        initial: The round's settled objects.
        points: Surface points (object frame) per object id, used to find the grasped object.
    """
    t_round = time.perf_counter()
    scene.load(initial)
    points = points if points is not None else {}
    for o in initial:
        if o.obj.id not in points:
            points[o.obj.id] = surface_points(o.obj.mesh, 0.004)
    placed = len(scene)
    attempts = successes = fails_in_row = 0
    reasons: list[str] = []
    lifted: list[bool] = []
    times: list[float] = []
    end, note = "max_steps", ""
    grip = cfg.gripper
    walls = tuple(scene.walls())  # static: the same for every step of the round
    start = getattr(policy, "start_round", None)
    if start is not None:
        objs = tuple((o.uid, o.obj, o.T_world_obj) for o in initial)
        start(SceneInfo(round_index, -1, np.eye(4), objs, np.random.default_rng([cfg.seed, round_index, 0]),
                        walls=walls))
    for step in range(cfg.step_limit):
        if len(scene) == 0:
            end = "clear"
            break
        view = scene.render(cfg.camera, cfg.depth_noise, np.random.default_rng([cfg.seed, round_index, step, 0]))
        present = scene.objects()
        info = SceneInfo(round_index, step, view.T_world_cam, tuple((o.uid, o.obj, o.T_world_obj) for o in present),
                         np.random.default_rng([cfg.seed, round_index, step, policy_seed(name)]), walls=walls)
        observe = getattr(policy, "observe", None)  # the oracle labels moved objects here, outside the timer
        if observe is not None:
            observe(info)
        t0 = time.perf_counter()
        grasp = policy(view.depth, view.K, view.mask if cfg.use_true_mask else None, info)
        times.append(time.perf_counter() - t0)
        if grasp is None:
            end, note = "no_grasp", str(getattr(policy, "last_error", ""))
            break
        by_uid = {o.uid: o for o in present}
        target = (by_uid[grasp.target_uid] if grasp.target_uid in by_uid
                  else _nearest(present, np.asarray(grasp.T_world_grasp)[:3, 3], points))
        others = [o for o in present if o.uid != target.uid]
        T_obj_grasp = np.linalg.inv(target.T_world_obj) @ np.asarray(grasp.T_world_grasp, dtype=float)
        width = (float(np.clip(grasp.width, grip.min_opening, grip.max_opening)) if np.isfinite(grasp.width)
                 else None)
        attempts += 1
        try:
            res = world.run_trial(target.obj, T_obj_grasp, width, T_table_obj=target.T_world_obj,
                                  neighbours=[(o.obj, o.T_world_obj) for o in others], obstacles=walls)
            ok, reason, up = bool(res.success), res.reason.name, bool(res.lifted)
            after = dict(zip([target.uid] + [o.uid for o in others], world.last_poses))
        except (PhysicsError, GripperError) as exc:
            ok, reason, up, after = False, "EXEC_ERROR", False, {}
            log.warning("round %d step %d: %s", round_index, step, exc)
        reasons.append(reason)
        lifted.append(up)
        if ok:
            successes += 1
            fails_in_row = 0
            after.pop(target.uid, None)
            scene.remove(target.uid)
        else:
            fails_in_row += 1
        scene.set_poses(after)
        scene.settle()
        scene.remove_outside()
        if fails_in_row >= cfg.max_consecutive_failures:
            end = "failures"
            break
    else:
        if len(scene) == 0:
            end = "clear"
    return RoundRow(round=round_index, policy=name, objects=tuple(o.obj.id for o in initial), placed=placed,
                    attempts=attempts, successes=successes, end=end, reasons=tuple(reasons),
                    plan_times_s=tuple(times), wall_time_s=time.perf_counter() - t_round,
                    lost=placed - successes - len(scene), note=note, lifted=tuple(lifted))


class _ObjectPool:
    """The object set, loaded lazily: each round draws ``n`` distinct loadable objects."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.specs = enumerate_objects(cfg.objects)
        if len(self.specs) < cfg.objects_per_round:
            raise ConfigError(f"objects: {len(self.specs)} objects in the set, fewer than objects_per_round "
                              f"= {cfg.objects_per_round}")
        self.loaded: dict[str, GraspableObject | None] = {}

    def get(self, i: int) -> GraspableObject | None:
        spec = self.specs[i]
        if spec.id not in self.loaded:
            try:
                self.loaded[spec.id] = load_object(spec, self.cfg.objects, self.cfg.gripper)
            except ObjectLoadError as exc:
                if not self.cfg.objects.skip_bad:
                    raise ConfigError(f"objects: {exc}") from None
                log.warning("skipping %s: %s", spec.id, exc)
                self.loaded[spec.id] = None
        return self.loaded[spec.id]

    def draw(self, rng: np.random.Generator) -> list[GraspableObject]:
        out: list[GraspableObject] = []
        for i in rng.permutation(len(self.specs)):
            obj = self.get(int(i))
            if obj is not None:
                out.append(obj)
            if len(out) == self.cfg.objects_per_round:
                return out
        raise ConfigError(f"objects: fewer than {self.cfg.objects_per_round} loadable objects in the set")


def run_benchmark(cfg: Config, policies: dict[str, Policy],
                  progress: Callable[[int], None] | None = None) -> list[RoundRow]:
    """Every round for every policy (round-major: each round's scene is built once and replayed per policy).

    The trial world is rebuilt for every grasp (``physics.reset = "rebuild"``) and the scene client for every round
    and replay, so no outcome depends on what ran before it.
    """
    pool = _ObjectPool(cfg)
    rows: list[RoundRow] = []
    points: dict[str, np.ndarray] = {}
    physics = replace(cfg.trial_physics, reset="rebuild")
    with ClutterScene(physics, cfg.gripper, cfg.layout) as scene, PhysicsWorld(physics, cfg.gripper) as world:
        for r in range(cfg.rounds):
            rng = np.random.default_rng([cfg.seed, r])
            objects = pool.draw(rng)
            scene.generate(cfg.scene, objects, rng)
            initial = scene.objects()
            for name, policy in policies.items():
                rows.append(run_round(cfg, r, name, policy, scene, world, initial, points))
            if progress is not None:
                progress(r)
    return rows


def evaluate(cfg: Config) -> str:
    """Run the benchmark; write report.json, report.md and clutter.png into ``cfg.out``; returns the folder."""

    set_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    policies, skipped = build_policies(cfg)
    if not policies:
        raise ConfigError(f"policies: nothing to run ({'; '.join(f'{k}: {v}' for k, v in skipped.items())})")
    protocol = cfg.named_protocol.summary(cfg.physics, cfg.gripper, cfg.depth_noise)
    log.info("clutter benchmark: %s, %d rounds x %d objects, policies %s, protocol %s (%.0f N per finger)", cfg.scene,
             cfg.rounds, cfg.objects_per_round, list(policies), cfg.protocol, protocol["grip_force_n"])
    t0 = time.perf_counter()
    rows = run_benchmark(cfg, policies, progress=lambda r: log.info("round %d/%d", r + 1, cfg.rounds))
    summary = summarise(rows, tuple(policies), confidence=cfg.confidence, resamples=cfg.bootstrap, seed=cfg.seed)
    report = {
        "kind": "clutter", "scene": cfg.scene, "protocol": protocol, "rounds": cfg.rounds,
        "objects_per_round": cfg.objects_per_round,
        "policies": summary, "skipped": skipped, "confidence": cfg.confidence,
        "wall_time_s": time.perf_counter() - t0, "config": to_dict(cfg),
        "round_rows": [asdict(r) for r in rows],
    }
    (out / "report.json").write_text(json.dumps(json_safe(report), indent=1) + "\n")
    (out / "report.md").write_text(report_markdown(report))
    plot_clutter(summary, out / "clutter.png", scene=cfg.scene, confidence=cfg.confidence, rounds=cfg.rounds)
    return str(out)


def _pct(x: float) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:.1f}%"


def _ci(ci: Sequence[float]) -> str:
    return "n/a" if ci[0] is None or not np.isfinite(ci[0]) else f"{100 * ci[0]:.1f}-{100 * ci[1]:.1f}%"


def _ms(x: float) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{1000 * x:.0f} ms"


def report_markdown(report: dict) -> str:
    """The Markdown summary (GSR and DR with bootstrap intervals, planning times, round ends, outcomes)."""
    pct = int(round(100 * report["confidence"]))
    proto = report.get("protocol") or {}
    lines = [f"# Clutter removal: {report['scene']}, {report['rounds']} rounds x {report['objects_per_round']} "
             f"objects, protocol {proto.get('name', 'n/a')}\n",
             "Every policy on the same rounds (objects, settled scene, camera draws); grasps executed in pybullet with "
             "the other objects present; a round ends when the table is clear, the policy finds no grasp, or after "
             "two failed grasps in a row. Intervals: percentile bootstrap over rounds.\n",
             f"Protocol {proto.get('name', 'n/a')}: {proto.get('grip_force_n', math.nan):g} N per finger, "
             f"{'noisy' if proto.get('execution_noise') else 'nominal'} execution. GSR: held through the lift, "
             "shake and hold; GSR (VGN): held after the lift (VGN / GIGA's criterion), over the same attempts.\n",
             f"| policy | GSR | {pct}% CI | GSR (VGN) | {pct}% CI | DR | {pct}% CI | attempts | plan p50 | plan p95 | "
             "s / round | ends |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in report["policies"].items():
        ends = ", ".join(f"{k} {v}" for k, v in s["ends"].items())
        lines.append(f"| {name} | {_pct(s['gsr'])} | {_ci(s['gsr_ci'])} | {_pct(s['gsr_vgn'])} | "
                     f"{_ci(s['gsr_vgn_ci'])} | {_pct(s['dr'])} | {_ci(s['dr_ci'])} | "
                     f"{s['attempts']} | {_ms(s['plan_p50_s'])} | {_ms(s['plan_p95_s'])} | "
                     f"{s['round_time_s']:.1f} | {ends} |")
    lines.append("\nOutcomes of the attempts:\n")
    for name, s in report["policies"].items():
        lines.append(f"- {name}: " + (", ".join(f"{k} {v}" for k, v in s["outcomes"].items()) or "-"))
    for name, why in report.get("skipped", {}).items():
        lines.append(f"- {name}: skipped ({why})")
    return "\n".join(lines) + "\n"
