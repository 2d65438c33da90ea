"""Write the pretrained models' model card (``pretrained/README.md``) from what the runs recorded.

    python -m scripts.model_card [--out pretrained] [--runs runs/pretrained] [--data data/pretrained]
                                 [--heldout data/heldout]                  (the ``card`` step of make pretrained)

Every figure comes from a file: ``pretrained/manifest.json`` (files, sizes, training times), the training and
held-out datasets' ``manifest.json`` (objects, counts, config hashes, generation time) and the ``report.json`` of
each evaluation under ``RUNS/eval/`` (``scripts.pretrained``'s ``evaluate`` step). An evaluation that has not run
is listed as "not measured", never filled in.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from dataset_gen.config import ConfigError, from_dict
from dataset_gen.observe.noise import NoiseConfig
from dataset_gen.sim.decompose import as_recorded
from models.benchmark.onpolicy_ranking import markdown
from models.benchmark.paired import paired_lines, report_paired
from models.label_rules import LabelConfig, describe_label
from scripts.recipe_runs import FINETUNE, final_run, kind_runs, read_json
from scripts.results import machine_line

ROOT = Path(__file__).resolve().parents[1]


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m scripts.model_card", description=__doc__.split("\n\n", 2)[2])
    p.add_argument("--out", default="pretrained", help="folder of the exported models and of README.md")
    p.add_argument("--runs", default="runs/pretrained", help="training runs and RUNS/eval/ reports")
    p.add_argument("--data", default="data/pretrained", help="training dataset")
    p.add_argument("--heldout", default="data/heldout", help="held-out dataset")
    return p


def _pct(x: Any) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * float(x):.1f}%"


def _ci(ci: Any) -> str:
    if not ci or any(v is None for v in ci):
        return "n/a"
    return f"{100 * float(ci[0]):.1f}-{100 * float(ci[1]):.1f}"


def _num(x: Any, fmt: str = ".3f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(float(x), fmt)


def _ms(x: Any) -> str:
    return "n/a" if x is None else f"{1000 * float(x):.0f} ms"


def _table_head(*cells: str) -> list[str]:
    """A markdown table's header row and its separator (one ``---`` per column)."""
    return ["| " + " | ".join(cells) + " |", "|" + "---|" * len(cells)]


RECIPE_LIMIT_S = 2 * 3600.0  # the recipe's budget on one 2-core machine (issue 30)


# A complete run records these (the card untimed; onpolicy, optional, counts in the time when it ran).
RECIPE_STEPS = ("dataset", "train", "export", "evaluate")


def run_section(runs: Path) -> list[str]:
    """The run this card describes: commit, machine and each step's wall time (``RUNS/recipe.json``,
    ``RUNS/environment.json``: :mod:`scripts.pretrained`). The budget is judged only when every step of the recipe
    was recorded as finished; failed calls count in the time."""
    rec = read_json(runs / "recipe.json")
    recorded = (rec or {}).get("steps")
    calls = [c for c in recorded if isinstance(c, dict)] if isinstance(recorded, list) else []
    if not calls:
        return ["Not recorded (`RUNS/recipe.json` not found: the models come from a run older than the recipe's "
                "record)."]
    steps: dict[str, float] = {}
    for call in calls:
        name = str(call.get("step", "?"))
        steps[name] = steps.get(name, 0.0) + float(call.get("wall_s") or 0.0)
    failed = sum(1 for c in calls if c.get("ok") is False)
    commits = sorted({(c.get("commit") or "not recorded", bool(c.get("dirty"))) for c in calls})
    total = sum(steps.values())
    ends = [c.get("ended") for c in calls if c.get("ended")]
    done = {str(c.get("step")) for c in calls if c.get("ok") is not False}
    missing = [s for s in RECIPE_STEPS if s not in done]
    verdict = (f"budget {RECIPE_LIMIT_S / 60:.0f} min: " + ("met" if total <= RECIPE_LIMIT_S else "not met")
               if not missing else f"incomplete: {', '.join(missing)} not recorded as finished, so the budget is "
                                   "not judged")
    return [f"- Commit: {', '.join(f'`{c[:12]}`' + (' (tree dirty)' if d else '') for c, d in commits)}"
            f"{' (the run resumed across commits)' if len(commits) > 1 else ''}; "
            f"last step ended {max(ends) if ends else '?'}.",
            f"- Machine: {machine_line(read_json(runs / 'environment.json'))} (`environment.json` beside the runs).",
            cache_line((rec or {}).get("cache")),
            "- Wall time per step: " + ", ".join(f"{k} {v / 60:.1f} min" for k, v in steps.items())
            + f"; **{total / 60:.1f} min in all** ({verdict})"
            + (f"; {failed} failed call(s) included" if failed else "") + "."]


def cache_line(cache: Any) -> str:
    """Where the run's convex decompositions were cached and how many were there when it started (``cache`` of
    ``RUNS/recipe.json``; 0 means the run computed every one in its own time, as on a fresh machine)."""
    if not isinstance(cache, dict) or not isinstance(cache.get("decompositions_at_start"), int):
        return ("- Convex decompositions: not recorded (a run before the recipe recorded its cache: it may have read "
                "decompositions made by earlier work, outside its wall time).")
    held = cache["decompositions_at_start"]
    return (f"- Convex decompositions: cached in `{cache.get('dir', '?')}`, which held {held} when the run started"
            + (" (every one was computed in the run's time, as on a fresh machine)." if held == 0 else
               f" (up to {held} were read, not computed: a fresh machine spends about 5 s of one core on each)."))


def _noise_words(raw: Any) -> str:
    """A recorded noise model (a NoiseConfig's dict) in words: its preset's name, else its terms."""
    try:
        noise = from_dict(NoiseConfig, raw or {}, where="noise")
    except ConfigError:
        return "(not readable)"
    name = noise.preset_name()
    return f"`{name}`" if name and name != "clean" else " + ".join(noise.terms()) or "none"


def protocol_words(rep: dict | None) -> str:
    """A report's closed-loop protocol in words, from what it recorded ("not recorded" for a missing field)."""
    p = (rep or {}).get("protocol") or {}
    if not p:
        return "Protocol not recorded."
    force = p.get("grip_force_n")
    noisy = p.get("execution_noise")
    return (f"Protocol `{p.get('name', 'not recorded')}`: "
            f"{f'{force:g} N' if isinstance(force, (int, float)) else 'grip force not recorded'} per finger, "
            f"{'noisy' if noisy else 'nominal' if noisy is False else 'not recorded'} execution, depth noise "
            f"{_noise_words(p.get('depth_noise'))}. Success: {p.get('success', 'not recorded')}; VGN's: "
            f"{p.get('success_vgn', 'not recorded')}.")


def files_section(manifest: dict | None) -> list[str]:
    if not manifest:
        return ["No `manifest.json`: run `make pretrained`."]
    lines = _table_head("file", "size", "sha256", "trained", "train wall time")
    for name, f in sorted(manifest.get("files", {}).items()):
        wall = f.get("train_wall_s")
        lines.append(f"| `{name}` | {f['size_bytes'] / 1e6:.2f} MB | `{f['sha256'][:16]}...` | "
                     f"`{f.get('train_config', '')}` | {_num(wall / 60, '.1f') + ' min' if wall else 'n/a'} |")
    return lines


def data_section(data: dict | None, heldout: dict | None) -> list[str]:
    lines = []
    for title, m in (("training", data), ("held-out", heldout)):
        if not m:
            lines.append(f"- {title} dataset: not found")
            continue
        c, t = m.get("stats", {}).get("counts", {}), m.get("timing", {})
        lab = m.get("stats", {}).get("labels", {})
        succ = lab.get("physics/success", {}).get("mean")
        gfo = lab.get("analytic/gfo_margin", {}).get("positive_rate")
        lines.append(
            f"- {title}: `{m['config'].get('name')}` (config hash `{m['config_hash'][:12]}`): {c.get('objects_done')} "
            f"objects ({c.get('objects_skipped', 0)} skipped, split {c.get('split_objects')}), {c.get('grasps')} "
            f"grasps, {c.get('physics_trials')} physics trials, {c.get('image_records')} crops, "
            f"{c.get('cloud_grasps')} cloud grasps, {c.get('scenes', 0)} clutter scenes "
            f"({c.get('scene_image_records', 0)} crops, {c.get('scene_neighbour_collisions', 0)} grasps hitting a "
            f"neighbour); physics success {_pct(succ)}, `gfo_margin >= 1` {_pct(gfo)}; "
            f"{_work_hours(t)}")
    return lines


def _work_hours(t: dict) -> str:
    """The work units' wall hours and, where they recorded it (``timing.worker_cpu_s``, per stage), their CPU
    core-hours: the wall time also counts a unit's waits for a core, as an idle-priority job's are."""
    wall = f"work units: {_num(sum(t.get('worker_s', {}).values()) / 3600, '.2f')} h of wall time"
    cpu = t.get("worker_cpu_s")
    if not isinstance(cpu, dict):
        return f"{wall} (no CPU time recorded)"
    missing = int(t.get("units_without_cpu_s", 0))
    note = f"; CPU not recorded for {missing} of {t.get('units', '?')} units" if missing else ""
    return f"{wall}, {_num(sum(cpu.values()) / 3600, '.2f')} core-hours of CPU{note}"


def gqcnn_section(rep: dict | None) -> list[str]:
    if not rep:
        return ["Not measured (run `python -m scripts.pretrained --steps evaluate`)."]
    lines = [f"{rep['n_crops']} crops of {rep['n_objects']} held-out objects (`{rep['dataset']}`), trained on "
             f"`{rep.get('trained_label')}`.", "",
             *_table_head("score", "label", "ROC-AUC", "per object", "accuracy", "AP")]
    for pname, per in rep["predictors"].items():
        for lname, r in per.items():
            if r.get("available"):
                lines.append(f"| {pname} | {lname} | {_num(r['roc_auc'])} | {_num(r.get('roc_auc_per_object'))} | "
                             f"{_num(r['accuracy'])} | {_num(r['average_precision'])} |")
    return lines


def onpolicy_section(rep: dict | None) -> str:
    """The on-policy ranking report's table (held-out candidates mined by the first-stage planner)."""
    if not rep:
        return ("Not measured (mine the held-out candidates with `python -m models.sixdof.onpolicy`, then run the "
                "config; docs/sampler.md).")

    text = markdown(rep).split("\n", 2)
    return (text[0].removeprefix("# On-policy ranking: ") + ". Per evaluator: ROC-AUC against physics success, the "
            "physics success of each view's best-scored candidate (the planner's pick), a uniform pick, the mining "
            "plan's first grasp, and the candidates kept at each score threshold.\n\n" + text[2].rstrip())


def sampler_section(rep: dict | None) -> list[str]:
    if not rep:
        return ["Not measured."]
    lines = [f"{rep.get('num_views')} views of {rep.get('num_objects')} held-out objects; success = "
             f"{rep.get('label')}.", "",
             *_table_head("method", "samples", "success", "coverage", "curve area", "physics success",
                          "physics best @ cov", "physics curve area", "collide (plan test)", "s / view")]
    for name, m in rep.get("methods", {}).items():
        p = m.get("physics") or {}
        lines.append(f"| {name} | {m.get('num_samples')} | {_pct(m.get('success_rate'))} | {_pct(m.get('coverage'))} | "
                     f"{_num(m.get('curve_area'))} | {_pct(p.get('success_rate'))} | "
                     f"{_num(p.get('best_success_at_target_coverage'))} | {_num(p.get('curve_area'))} | "
                     f"{_pct(m.get('plan_collision_fraction'))} | {_num(m.get('seconds_per_view'), '.2f')} |")
    t, p = rep.get("target", {}), rep.get("plan_seconds_per_view", {})
    lines += ["", f"Target {t.get('description')}: measured {_num(t.get('measured'))} ({t.get('source')}): "
                  f"{'met' if t.get('met') else 'not met'}. Planner order per view: p50 {_ms(p.get('p50'))}, "
                  f"p95 {_ms(p.get('p95'))}."]
    own = [(name, (m.get("physics") or {}).get("sample_ranking")) for name, m in rep.get("methods", {}).items()]
    if any(r for _, r in own):
        lines.append("Each method's score vs the physics outcome of its own physics-checked samples (the ranking the "
                     "planner relies on): " + "; ".join(f"{name} ROC-AUC {_num(r.get('auc'))} pooled, "
                                                        f"{_num(r.get('auc_per_object'))} per object ({r.get('n')})"
                                                        for name, r in own if r) + ".")
    for key, r in (rep.get("evaluator_ranking") or {}).items():
        lines.append(f"Evaluator on the views' labelled grasps, {key.replace('_', ' ')}: ROC-AUC {_num(r.get('auc'))} "
                     f"pooled, {_num(r.get('auc_per_object'))} per object ({r.get('n')} grasps).")
    sr = rep.get("split_ranking")
    if sr:
        lines.append("")
        lines.append(f"Evaluator on every stored grasp of the held-out split ({sr.get('views')} views, "
                     f"{(sr.get('vs_physics') or {}).get('n')} grasps; physics = the stored "
                     f"`{sr.get('physics_label')}`):")
        lines.append("")
        lines += _table_head("score", "vs", "ROC-AUC", "per object")
        for name, key in (("evaluator", "vs_label"), ("evaluator", "vs_physics"),
                          (f"`{sr.get('reference')}` (the label column)", "reference_vs_physics")):
            r = sr.get(key)
            if r:
                lines.append(f"| {name} | {key.rsplit('_', 1)[-1]} | {_num(r.get('auc'))} | "
                             f"{_num(r.get('auc_per_object'))} |")
    return lines


def policy_section(rep: dict | None) -> list[str]:
    if not rep:
        return ["Not measured."]

    lines = [protocol_words(rep), "",
             *_table_head("policy", "trials", "success", "95% CI", "success (VGN)", "plan p50 / p95")]
    for name, s in rep.get("summary", {}).items():
        lines.append(f"| {name} | {s['trials']} | {_pct(s['success_rate'])} | {_ci(s.get('ci'))} | "
                     f"{_pct(s.get('success_rate_vgn'))} | "
                     f"{_ms(s.get('plan_time_p50_s'))} / {_ms(s.get('plan_time_p95_s'))} |")
    paired = report_paired(rep)
    return lines + (["", "Paired, scene by scene:", "", *paired_lines(paired)] if paired else [])


def clutter_section(reps: dict[str, dict | None]) -> list[str]:
    rounds = sorted({f"{r.get('rounds')} rounds x {r.get('objects_per_round')} objects" for r in reps.values() if r})
    words = sorted({protocol_words(r) for r in reps.values() if r})
    lines = [f"{' / '.join(rounds) or 'Not measured'} per scene (`configs/eval/clutter.yaml`). {' '.join(words)}", "",
             *_table_head("scene", "policy", "GSR", "95% CI", "GSR (VGN)", "DR", "95% CI", "attempts",
                          "plan p50 / p95")]
    for scene, rep in reps.items():
        if not rep:
            lines.append(f"| {scene} | not measured | | | | | | | |")
            continue
        for name, s in rep["policies"].items():
            lines.append(f"| {scene} | {name} | {_pct(s.get('gsr'))} | {_ci(s.get('gsr_ci'))} | "
                         f"{_pct(s.get('gsr_vgn'))} | {_pct(s.get('dr'))} | "
                         f"{_ci(s.get('dr_ci'))} | {s.get('attempts')} | {_ms(s.get('plan_p50_s'))} / "
                         f"{_ms(s.get('plan_p95_s'))} |")
        for name, why in (rep.get("skipped") or {}).items():
            lines.append(f"| {scene} | {name}: skipped ({why}) | | | | | | | |")
    return lines


TEMPLATE = """# Pretrained models: model card

Three models trained on CPU from {objects} (the training dataset below, with its own object-wise train / val / test
split); **850-999 never enter any training or tuning run**: every figure here is measured on them.
Reproduce everything with `make pretrained` (dataset, training, export, evaluation, this card; docs/pretrained.md);
each step resumes. This card is written by `python -m scripts.model_card` from the files the runs left: nothing is
typed in.

## The run
{run}

## Files
{files}

Checkpoints hold weights and graspq metadata only (no optimizer state, no pickled code: they load with
`weights_only=True`); `manifest.json` records each file's source run and checkpoint and the dataset config hash.
Use them with `GraspPlanner.pretrained()` / `GraspPlanner.pretrained("6dof")` or `predict.py` without `--checkpoint`.

## Data and label
{data}
- {sensors}
- {scenes}

{labels}
- `analytic/gfo_margin >= 1`: the grasp-force optimisation of seed 002 over pad-patch contacts,
  averaged over {gfo_samples} robust samples of pose, friction, mass and centre of mass, holds the physics
  protocol's weight + lift + shake loads with the set 5 N grip (docs/labels.md: the analytic label that best
  predicts the pybullet check: AUC 0.86 on the label report's objects, random_urdfs 700-739; labels made at the
  headline protocol's 20 N rank its outcomes no better, 40 objects: docs/protocol.md).
- `physics/success_rate >= 0.5`: the dataset's own pybullet check (floating hand, 2 perturbed trials per grasp)
  held in at least one of them.
- Grasps that hit a neighbour or a container wall in a clutter scene are negatives.
- Training configs: `configs/train/{{gqcnn,vae,evaluator}}_pretrained.yaml` (the three side by side, one thread each,
  at most {train_minutes}; the best validation checkpoint is kept){finetune}.

## GQ-CNN on held-out objects (`configs/eval/gqcnn_pretrained.yaml`)
{gqcnn}

## 6-DoF sampler on held-out objects (`configs/eval/sampler_pretrained.yaml`)
{sampler}
{onpolicy}
## Single held-out objects in the closed loop (`configs/eval/policy_pretrained.yaml`)
{policy}

## Clutter removal on random_urdfs 850-999
{clutter}

## Limitations
- Trained and measured in simulation only (pybullet, rendered depth); the label is analytic (grasp-force
  optimisation), the physics check is the judge of every closed-loop figure.
- CPU budget: {objects} and {train_minutes} of training (the <= 2 h recipe); more data and time are the obvious
  next step (`configs/dataset/large.yaml`).
- The panda gripper (8 cm opening); other grippers need their own dataset.
{shapes}- The targets these figures are held to, and which are met: the README's "Where we stand".
"""


def gfo_samples(manifest: dict | None) -> str:
    """How the training dataset drew the grasp-force label's robust samples (from its recorded config)."""
    noise = (((((manifest or {}).get("config") or {}).get("analytic") or {}).get("gfo") or {}).get("noise")) or {}
    if "num_samples" not in noise:
        return "(not recorded)"
    kind = "Latin-hypercube" if noise.get("stratified", False) else "plain Monte Carlo"
    return f"{noise['num_samples']} {kind}"


def _run_config(run: Path) -> dict:
    path = run / "config.yaml"
    return (yaml.safe_load(path.read_text()) if path.is_file() else None) or {}


def _recorded_runs(runs: Path, kind: str) -> list[Path]:
    """The runs of ``kind`` that saved a config (the first run, then its fine-tuning run when it was trained)."""
    return [run for run in kind_runs(runs, kind) if (run / "config.yaml").is_file()]


def _mined_note(folder: str) -> str:
    """What an on-policy folder holds and how it was labelled, from its index and saved config."""
    index = read_json(Path(folder) / "index.json") or {}
    counts = [r.get("count", 0) for r in (index.get("shards") or {}).values()]
    if not counts:
        return f"the on-policy grasps of `{folder}` (index not found)"
    cfg = _run_config(Path(folder))
    phys = cfg.get("physics") or {}
    how = (f"the dataset's protocol with {', '.join(f'{k}: {v}' for k, v in phys.items())}" if phys
           else "the dataset's protocol")
    stride = int(cfg.get("view_stride") or 1)
    views = f", one view in {stride}," if stride > 1 else ""
    return f"{sum(counts):,} on-policy grasps from {len(counts)} cloud shards{views} in `{folder}` (physics: {how})"


def finetune_note(runs: Path) -> str:
    """How the fine-tuned kinds were trained, round by round, from their runs' saved configs and the on-policy
    grasps' index ("" when none was): only the finished rounds the export took (:func:`kind_runs`), so a round that
    was stopped or is still running is not described as the exported model's."""
    parts = []
    for kind in FINETUNE:
        for run in kind_runs(runs, kind)[1:]:
            name = run.name
            cfg = _run_config(run)
            if not cfg:
                break
            t, d = cfg.get("trainer") or {}, cfg.get("data") or {}
            mined = [_mined_note(folder) for folder in d.get("extra_grasps") or []]
            extra = d.get("extra_label")
            label = (f"; positives: `{describe_label(from_dict(LabelConfig, extra, where=f'{name} data.extra_label'))}`"
                     if extra else "")
            on = (f" on {', '.join(mined)}, the previous planner's own candidates on the train and val views{label}, "
                  f"a share of {d.get('extra_fraction', 0):g} of each item from them," if mined else "")
            parts.append(f"; then the {kind} was fine-tuned from that checkpoint{on} by "
                         f"`configs/train/{name}_pretrained.yaml` (lr {t.get('lr')}, hard-negative share "
                         f"{d.get('hard_negative_fraction')}, at most {cfg.get('max_minutes', 0):g} min)")
    return "".join(parts) + ("; the last run's best checkpoint is the one exported" if parts else "")


def train_labels(runs: Path) -> str:
    """Each model's training label as its saved config records it, one bullet line per distinct label."""
    by_label: dict[str, list[str]] = {}
    for kind in ("gqcnn", "vae", "evaluator"):
        cfg = _run_config((_recorded_runs(runs, kind) or [final_run(runs, kind)])[-1])
        raw = (cfg.get("data") or {}).get("label")
        text = describe_label(from_dict(LabelConfig, raw, where=f"{kind} data.label")) if raw else "(not recorded)"
        arch = (cfg.get("model") or {}).get("arch") if kind == "evaluator" else None
        by_label.setdefault(f"`{text}`", []).append(kind + (f" ({arch})" if arch else ""))
    return "\n".join(f"- Label of {', '.join(kinds)}: {text}." for text, kinds in by_label.items())


def _legacy_shapes(manifest: dict | None) -> bool:
    dec = ((((manifest or {}).get("config") or {}).get("physics") or {}).get("decomposition"))
    return isinstance(dec, dict) and as_recorded(dec)["max_outside"] is None


def shapes_note(manifest: dict | None, heldout: dict | None = None) -> str:
    """Limitation lines for a training (and held-out) dataset whose physics labels simulated legacy shapes (no
    decomposition fidelity test)."""
    out = ""
    if _legacy_shapes(manifest):
        out += ("- The training dataset's physics labels simulated the legacy convex decomposition (recorded\n"
                "  without `max_outside`): hulls that stand up to several mm off the mesh the camera renders\n"
                "  (docs/physics.md, \"Fidelity of the simulated shape\"). `make pretrained` now labels with faithful\n"
                "  shapes.\n")
    if _legacy_shapes(heldout):
        out += ("- The held-out dataset's stored physics labels (the rankings of stored grasps above) simulated the\n"
                "  legacy shapes too, as did the first on-policy ranking's candidates; the closed-loop, clutter and\n"
                "  sampler figures ran their own physics with the code's default, faithful shapes.\n")
    return out


def train_minutes(runs: Path) -> str:
    """Each run's ``max_minutes`` as its saved config records it, e.g. "gqcnn 15 min, vae 60 min"."""
    parts = []
    for kind in ("gqcnn", "vae", "evaluator"):
        minutes = [_run_config(run).get("max_minutes") for run in _recorded_runs(runs, kind)]
        parts.append(f"{kind} {' + '.join(f'{m:g}' for m in minutes)} min"
                     if minutes and all(isinstance(m, (int, float)) and m > 0 for m in minutes)
                     else f"{kind} (no time limit recorded)")
    return ", ".join(parts)


def objects_words(manifest: dict | None) -> str:
    """The training objects as its config names them, e.g. "`random_urdfs` 000-239"."""
    sources = ((((manifest or {}).get("config") or {}).get("objects") or {}).get("sources")) or []
    words = []
    for src in sources:
        rng, ids = src.get("range"), src.get("ids")
        if src.get("kind") == "random_urdfs" and isinstance(rng, list) and len(rng) == 2:
            words.append(f"`random_urdfs` {rng[0]:03d}-{rng[1] - 1:03d}")
        elif src.get("kind") == "random_urdfs" and ids:
            words.append(f"`random_urdfs` {', '.join(f'{i:03d}' for i in ids)}")
        else:
            words.append(f"a {src.get('kind')} {src.get('shape', '')}".rstrip())
    return ", ".join(words) or "(objects not recorded)"


def sensors_line(manifest: dict | None) -> str:
    """How the training images' depth noise was drawn (``noise`` / ``noise_mix`` of the recorded config)."""
    cfg = (manifest or {}).get("config")
    if not cfg:
        return "Sensor noise: not recorded."
    mix = cfg.get("noise_mix") or []
    if mix:
        return (f"Sensor noise: each training image draws one of {len(mix)} sensor models (`noise_mix`: "
                f"{', '.join(_noise_words(m) for m in mix)}; docs/observations.md).")
    return f"Sensor noise: {_noise_words(cfg.get('noise'))} for every image."


def scenes_line(manifest: dict | None) -> str:
    cfg = (manifest or {}).get("config")
    if not cfg:
        return "Clutter scenes: not recorded."
    sc = cfg.get("scenes") or {}
    if not sc.get("count"):
        return "No clutter scenes."
    return (f"{sc['count']} clutter scenes of {sc.get('objects_per_scene')} objects, kinds "
            f"{', '.join(sc.get('kinds') or [])} in turn (bin / tray: walls static in the physics; docs/scenes.md).")


def onpolicy_sections(ev: Path) -> str:
    """The on-policy rankings, when their reports exist (the recipe's evaluation does not mine held-out candidates)."""
    reps = [(name, read_json(ev / name / "report.json")) for name in
            ("onpolicy_ranking", "onpolicy_ranking_table", "onpolicy_ranking_table8")]
    if not any(r for _, r in reps):
        return ("\nThe evaluator's ranking of the planner's own candidates on held-out objects is not measured: the "
                "recipe's evaluation mines none (`configs/eval/onpolicy_ranking_table.yaml` does, with its evaluators "
                "set to this run's, docs/sampler.md).\n")
    heads = {"onpolicy_ranking": "The evaluator on the planner's own candidates",
             "onpolicy_ranking_table": "The same candidates labelled as the closed loop executes them (table mode)",
             "onpolicy_ranking_table8": "The same candidates, each labelled by 8 noisy executions"}
    return "".join(f"\n## {heads[name]} (`configs/eval/{name}.yaml`)\n{onpolicy_section(rep)}\n"
                   for name, rep in reps if rep)


def write_card(out: Path, runs: Path, data: Path, heldout: Path) -> Path:
    """Render the card into ``out/README.md``; returns its path."""
    ev = runs / "eval"
    dm = read_json(data / "manifest.json")
    text = TEMPLATE.format(
        objects=objects_words(dm),
        run="\n".join(run_section(runs)),
        sensors=sensors_line(dm),
        scenes=scenes_line(dm),
        files="\n".join(files_section(read_json(out / "manifest.json"))),
        gfo_samples=gfo_samples(read_json(data / "manifest.json")),
        train_minutes=train_minutes(runs),
        shapes=shapes_note(read_json(data / "manifest.json"), read_json(heldout / "manifest.json")),
        finetune=finetune_note(runs),
        labels=train_labels(runs),
        data="\n".join(data_section(read_json(data / "manifest.json"), read_json(heldout / "manifest.json"))),
        gqcnn="\n".join(gqcnn_section(read_json(ev / "gqcnn" / "report.json"))),
        sampler="\n".join(sampler_section(read_json(ev / "sampler" / "report.json"))),
        policy="\n".join(policy_section(read_json(ev / "policy" / "report.json"))),
        onpolicy=onpolicy_sections(ev),
        clutter="\n".join(clutter_section({s: read_json(ev / f"clutter_{s}" / "report.json")
                                           for s in ("packed", "pile")})),
    )
    out.mkdir(parents=True, exist_ok=True)
    path = out / "README.md"
    path.write_text(text)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    path = write_card(Path(args.out), Path(args.runs), Path(args.data), Path(args.heldout))
    print(f"model card: wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
