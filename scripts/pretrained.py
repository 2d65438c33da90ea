"""The pretrained recipe (`make pretrained`): dataset -> train GQ-CNN, VAE, evaluator -> export -> evaluate -> card
(an on-policy round after the training only when ``--steps`` names ``onpolicy``).

    python -m scripts.pretrained [--root DIR] [--workers N] [--skip-dataset] [--steps dataset,gqcnn,...]
                                                                                  (what ``make pretrained`` runs)

The recipe is sized to run from an empty folder to exported, evaluated models and their card in at most 2 hours
on one 2-core machine (docs/pretrained.md). ``--root DIR`` (or ``$GRASPQ_RECIPE_ROOT``) puts every product
(``DIR/data/...``, ``DIR/runs/pretrained``) outside the repository, so that a stopped run continues from there;
each step's wall time goes to ``RUNS/recipe.json`` with the commit and the machine (``RUNS/environment.json``).

Steps, in this order, each resumable and skipped when its output is already there:

``dataset``   ``python -m dataset_gen --config configs/dataset/pretrained.yaml --out DATA --workers N --resume``
              (skipped when DATA holds a finished dataset of that config).
``gqcnn``, ``vae``, ``evaluator``
              ``python train.py --config configs/train/<kind>_pretrained.yaml data.root=DATA out=RUNS/<kind>``
              (train.py resumes from ``last.ckpt``; skipped once this script recorded the run as finished in
              ``RUNS/<kind>/pretrained_train.json``, or a GQ-CNN run wrote its ``metrics.json``). Every call's wall
              time is kept in ``pretrained_train_calls.json``; the finished run's ``wall_s`` is their sum.
``onpolicy``  not a default step (``--steps dataset,gqcnn,vae,evaluator,onpolicy,export,evaluate,card`` runs it):
              after the training, the evaluator's fine-tuning round (:data:`ONPOLICY_ROUNDS`): mine the planner's own
              candidates on DATA's train and val views (every third view) with the VAE and the first-stage evaluator
              (``python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_table_pretrained.yaml``: table
              mode, faithful shapes; resumable) into ONPOLICY_TABLE, then fine-tune that evaluator on them
              (``configs/train/evaluator_exec_pretrained.yaml`` into ``RUNS/evaluator_exec`` with
              ``trainer.init_from`` = its best checkpoint and ``data.extra_grasps=[<mined>]``, the execution label).
              That run's best checkpoint is the evaluator exported.
``evaluate``  after ``export``: ``eval.py`` on the exported models into ``RUNS/eval/<name>`` (each skipped once it
              finished), two at a time, longest first, each as soon as its inputs are there (:data:`EVALUATIONS`):
              the sampler, the clutter benchmark (packed and pile, 40 rounds, headline protocol, random_urdfs
              850-999), the single-object loop and the GQ-CNN ranking. All but the clutter runs read the held-out
              dataset (``configs/dataset/heldout.yaml``: random_urdfs 850-924, never trained or tuned on, into
              HELDOUT). Its job needs no model: with ``--workers`` >= 2 and a step before the evaluate step, it
              starts with the first step at idle priority (:func:`idle_priority`: it runs on the cores the earlier
              steps leave idle); if it still runs when the evaluate step begins, it is restarted there at normal
              priority (``--resume``), else the evaluate step starts it.
``card``      ``OUT/README.md``, the model card, written from those files by :mod:`scripts.model_card`.
``export``    each kind's last run's ``checkpoints/best.ckpt`` -> ``OUT/<kind>.ckpt`` through
              :func:`models.pretrained.export_checkpoint` (weights + graspq metadata, <= 5 MB, verified), then
              ``OUT/manifest.json``: per file its size, sha256, source run and checkpoint, the dataset's config hash and
              the training wall time (skipped per file when the manifest already records that source and file).

The model card's figures come from the ``evaluate`` step (``--steps evaluate`` reruns only that). Every command is
printed before it runs, with this interpreter (``sys.executable``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dataset_gen import __version__
from dataset_gen.config import from_dict, load_yaml
from dataset_gen.environment import record_environment
from dataset_gen.job.pipeline import DatasetConfig, accepted_hashes
from dataset_gen.sim.decompose import default_cache_dir
from eval import git_state
from models.checkpoint import read_checkpoint
from models.pretrained import MAX_BYTES, export_checkpoint, pretrained_dir, sha256_file
from scripts.model_card import write_card
from scripts.recipe_runs import (  # re-exported: the recipe's run layout
    FINETUNE,  # noqa: F401 (re-exported)
    KINDS,
    ONPOLICY_ROUNDS,
    TRAIN_MARKER,
    best_checkpoint,
    final_run,
    kind_runs,
    read_json,
    run_dir,
    train_finished,
)

ROOT = Path(__file__).resolve().parents[1]
STEPS = ("dataset", *KINDS, "onpolicy", "export", "evaluate", "card")
DEFAULT_STEPS = tuple(s for s in STEPS if s != "onpolicy")  # the <= 2 h recipe: no on-policy round (docs/pretrained.md)
ROOT_ENV = "GRASPQ_RECIPE_ROOT"  # where the products go when --root is not given (default: the working directory)
RECIPE_RECORD = "recipe.json"  # RUNS/recipe.json: each step call's wall time, success, commit and end time
HELDOUT_CONFIG = "configs/dataset/heldout.yaml"
EVAL_MARKER = "pretrained_eval.json"


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of the ``evaluate`` step: ``eval.py --config CONFIG EXTRA... <checkpoints> out=RUNS/eval/NAME``.

    Attributes:
        name: Its folder under ``RUNS/eval`` (and its name in ``--evaluations``).
        config: The eval config.
        extra: Overrides of that config.
        checkpoints: ``(override key, kind)``: the exported ``<kind>.ckpt`` each key is set to.
        reads_heldout: It reads the held-out dataset (``data.root=HELDOUT``), so it waits for that job.
    """

    name: str
    config: str
    extra: tuple[str, ...]
    checkpoints: tuple[tuple[str, str], ...]
    reads_heldout: bool

    def overrides(self, out: Path, heldout: Path) -> list[str]:
        """The checkpoint (and held-out dataset) overrides, with the exported models in ``out``."""
        return ([f"{key}={_rel(out / f'{kind}.ckpt')}" for key, kind in self.checkpoints]
                + ([f"data.root={_rel(heldout)}"] if self.reads_heldout else []))


_CLUTTER_CKPTS = tuple((f"checkpoints.{k}", k) for k in ("gqcnn", "vae", "evaluator"))
_SIXDOF_CKPTS = (("vae_checkpoint", "vae"), ("evaluator_checkpoint", "evaluator"))
EVALUATIONS = (  # the model card's figures (pretrained/README.md), longest first: the order free lanes take them in
    Evaluation("sampler", "configs/eval/sampler_pretrained.yaml", (), _SIXDOF_CKPTS, True),  # 17.5 min (sixth run)
    Evaluation("clutter_packed", "configs/eval/clutter.yaml", ("scene=packed", "rounds=40"), _CLUTTER_CKPTS, False),
    Evaluation("clutter_pile", "configs/eval/clutter.yaml", ("scene=pile", "rounds=40"), _CLUTTER_CKPTS, False),
    Evaluation("policy", "configs/eval/policy_pretrained.yaml", (), (("gqcnn_checkpoint", "gqcnn"), *_SIXDOF_CKPTS),
               True),
    Evaluation("gqcnn", "configs/eval/gqcnn_pretrained.yaml", (), (("checkpoint", "gqcnn"),), True),
)
"""In the sixth recipe run: sampler 17.5 min, clutter packed 16.3, pile 7.8, the single-object loop 7.8, the GQ-CNN
ranking under one. :func:`step_evaluate`'s lanes each take the first one whose inputs are there (longest
processing time first: about 25 min for the five on two cores, against 37.5 in the sixth run's fixed lanes)."""
DATASET_CONFIG = "configs/dataset/pretrained.yaml"
TRAIN_CALLS = "pretrained_train_calls.json"  # every train.py call of a run (a resumed run has several)
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "graspq-pretrained/1"


class StepError(RuntimeError):
    """A step cannot run or failed (the message says which and why)."""


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m scripts.pretrained", description=__doc__.split("\n\n", 2)[2],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workers", type=int, default=2, help="dataset worker processes (default 2)")
    p.add_argument("--root", default=None,
                   help=f"folder under which the dataset and runs folders below lie (default ${ROOT_ENV}, else the "
                        "working directory): put it outside the repository so a stopped run resumes there")
    p.add_argument("--data", default=None, help="dataset folder (default ROOT/data/pretrained)")
    p.add_argument("--runs", default=None, help="training runs folder (default ROOT/runs/pretrained)")
    p.add_argument("--out", default=None,
                   help="where the exported models go (default ROOT/pretrained with a root, else pretrained/ or "
                        "$GRASPQ_PRETRAINED_DIR)")
    p.add_argument("--onpolicy-table", default=None,
                   help="on-policy grasps of the onpolicy step, table mode (default ROOT/data/onpolicy_table)")
    p.add_argument("--heldout", default=None, help="held-out dataset folder (default ROOT/data/heldout)")
    p.add_argument("--skip-dataset", action="store_true", help="do not run the dataset step (DATA must exist)")
    p.add_argument("--sequential", action="store_true",
                   help="train the three models one after the other (default: side by side, one thread each, each "
                        "logging to RUNS/<kind>/train.log)")
    p.add_argument("--steps", default=",".join(DEFAULT_STEPS),
                   help=f"comma-separated subset of {','.join(STEPS)} (run in that order; default: all but onpolicy)")
    names = ",".join(e.name for e in EVALUATIONS)
    p.add_argument("--evaluations", default=names,
                   help=f"the evaluate step runs only these (comma-separated subset of {names}; default: all). Two "
                        "calls with disjoint subsets can run side by side once the held-out dataset is finished "
                        "(before, each would start its own job on it)")
    return p


def _subset(text: str, names: Sequence[str], flag: str) -> list[str]:
    """The names of a comma-separated ``flag`` value, in the order of ``names``; unknown or none is a StepError."""
    asked = [s.strip() for s in text.split(",") if s.strip()]
    if not asked or any(s not in names for s in asked):
        raise StepError(f"{flag}: expected a comma-separated subset of {','.join(names)}, got {text!r}")
    return [n for n in names if n in asked]


def _evaluations(text: str) -> tuple[str, ...]:
    return tuple(_subset(text, [e.name for e in EVALUATIONS], "--evaluations"))


def _steps(text: str, skip_dataset: bool) -> list[str]:
    return [s for s in _subset(text, STEPS, "--steps") if not (s == "dataset" and skip_dataset)]


def _rel(path: str | Path) -> str:
    """``path`` relative to the working directory when it lies under it (shorter printed commands)."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def run_command(cmd: list[str], log: Path | None = None) -> int:
    """Print and run one command (inheriting stdout/stderr, or appending both to ``log``); returns its exit code."""
    print(f"+ {shlex.join(cmd)}" + (f" > {_rel(log)}" if log else ""), flush=True)
    if log is None:
        return subprocess.run(cmd, check=False).returncode
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as f:
        return subprocess.run(cmd, check=False, stdout=f, stderr=subprocess.STDOUT).returncode


def _write_json(path: Path, data: dict) -> None:
    """Atomic JSON write (a temporary file in the same folder, then a rename)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def dataset_finished(data: Path, config: str | Path = ROOT / DATASET_CONFIG) -> bool:
    """Whether ``data`` holds a finished dataset of ``config`` (same config hash, every object done or skipped)."""
    m = read_json(data / "manifest.json")
    if m is None or "labels" not in m.get("stats", {}):  # the label statistics are written by the final save only
        return False
    if any(o.get("status") not in ("done", "skipped") for o in m.get("objects", [])):
        return False

    cfg = from_dict(DatasetConfig, load_yaml(config), where=str(config))
    return m.get("config_hash") in {h[0] for h in accepted_hashes(cfg)}


def step_dataset(data: Path, workers: int) -> None:
    if dataset_finished(data):
        print(f"dataset: {_rel(data)} is finished (config {DATASET_CONFIG}): skipped", flush=True)
        return
    rc = run_command([sys.executable, "-m", "dataset_gen", "--config", _rel(ROOT / DATASET_CONFIG), "--out", _rel(data),
              "--workers", str(workers), "--resume"])
    if rc:
        raise StepError(f"dataset: python -m dataset_gen failed with exit code {rc}")


def step_train(kind: str, data: Path, runs: Path, log: bool = False) -> None:
    """Train ``kind``'s first run: ``configs/train/<kind>_pretrained.yaml`` into ``RUNS/<kind>``."""
    train_run(kind, data, runs, log)


def step_onpolicy(data: Path, mined: Sequence[Path], runs: Path, workers: int) -> None:
    """The evaluator's fine-tuning rounds (:data:`ONPOLICY_ROUNDS`; ``mined``: each round's folder): mine the
    planner's candidates on DATA's train and val views with the VAE and the previous round's evaluator (resumable),
    then fine-tune that evaluator on them from its best weights. A round whose run is trained is skipped."""
    vae = best_checkpoint(run_dir(runs, "vae"))
    previous = run_dir(runs, "evaluator")
    for (config, name), folder in zip(ONPOLICY_ROUNDS, mined, strict=True):
        run = run_dir(runs, name)
        if train_finished(run):
            print(f"onpolicy: {_rel(run)} is trained: skipped", flush=True)
            previous = run
            continue
        ckpts = {"vae": vae, "evaluator": best_checkpoint(previous)}
        missing = [f"{k} ({_rel(p)})" for k, p in ckpts.items() if not p.is_file()]
        if missing:
            raise StepError(f"onpolicy: no trained checkpoint for {', '.join(missing)}; run those steps first")
        rc = run_command([sys.executable, "-m", "models.sixdof.onpolicy", "--config", _rel(ROOT / config),
                          f"data.root={_rel(data)}", f"out={_rel(folder)}", f"vae_checkpoint={_rel(vae)}",
                          f"evaluator_checkpoint={_rel(ckpts['evaluator'])}", f"workers={max(1, workers)}"])
        if rc:
            raise StepError(f"onpolicy: python -m models.sixdof.onpolicy ({config}) failed with exit code {rc} "
                            "(rerun to resume)")
        train_run(name, data, runs, False, (f"trainer.init_from={_rel(ckpts['evaluator'])}",
                                            f"data.extra_grasps=[{_rel(folder)}]"))
        previous = run


def train_run(name: str, data: Path, runs: Path, log: bool = False, extra: Sequence[str] = ()) -> None:
    """One train.py run: ``configs/train/<name>_pretrained.yaml`` into ``RUNS/<name>`` (skipped when finished)."""
    out = run_dir(runs, name)
    if train_finished(out):
        print(f"{name}: {_rel(out)} is trained: skipped", flush=True)
        return
    config = ROOT / "configs" / "train" / f"{name}_pretrained.yaml"
    if not config.is_file():
        raise StepError(f"{name}: train config {_rel(config)} not found")
    t0 = time.time()
    rc = run_command([sys.executable, _rel(ROOT / "train.py"), "--config", _rel(config), f"data.root={_rel(data)}",
                      f"out={_rel(out)}", *extra], log=out / "train.log" if log else None)
    calls = record_train_call(out, time.time() - t0, rc)
    if rc:
        raise StepError(f"{name}: train.py failed with exit code {rc} (rerun to resume from its last.ckpt)")
    if not best_checkpoint(out).is_file():
        raise StepError(f"{name}: train.py wrote no checkpoint under {_rel(out)}/checkpoints")
    _write_json(out / TRAIN_MARKER, {"config": _rel(config), "data": _rel(data),
                                     "wall_s": round(sum(c["wall_s"] for c in calls), 1), "calls": len(calls),
                                     "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})


def record_train_call(run: Path, wall_s: float, rc: int) -> list[dict[str, Any]]:
    """Append one train.py call to ``run/TRAIN_CALLS`` and return every call recorded there.

    A run that was interrupted, or resumed to train longer, is trained by several calls (train.py resumes from its
    ``last.ckpt``); the marker's ``wall_s`` is their sum, the training time the run really took.
    """
    path = run / TRAIN_CALLS
    calls = (read_json(path) or {}).get("calls", [])
    calls.append({"wall_s": round(float(wall_s), 1), "rc": int(rc), "ended": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    _write_json(path, {"calls": calls})
    return calls


def _train_time(runs: Sequence[Path]) -> dict[str, float | None]:
    """What the runs of one kind record about their training time: this script's wall time of their train.py
    calls (summed over resumes and over a fine-tuning run), and train.py's own fit time (GQ-CNN ``metrics.json``)."""
    def total(values: list[Any]) -> float | None:
        return float(sum(values)) if values and all(isinstance(v, (int, float)) for v in values) else None

    walls = [(read_json(r / TRAIN_MARKER) or {}).get("wall_s") for r in runs]
    fits = [((read_json(r / "metrics.json") or {}).get("timing") or {}).get("fit_s") for r in runs]
    return {"train_wall_s": total(walls), "fit_s": total(fits)}


def step_export(data: Path, runs: Path, out: Path) -> dict[str, Any]:
    """Export every kind's best checkpoint into ``out`` and write ``out/manifest.json``; returns the manifest."""
    sources = {kind: best_checkpoint(final_run(runs, kind)) for kind in KINDS}
    missing = [f"{k} ({_rel(p)})" for k, p in sources.items() if not p.is_file()]
    if missing:
        raise StepError(f"export: no trained checkpoint for {', '.join(missing)}; run those steps first")
    dm = read_json(data / "manifest.json")
    data_hash = dm.get("config_hash") if dm else None
    out.mkdir(parents=True, exist_ok=True)
    old = (read_json(out / MANIFEST) or {}).get("files", {})
    files: dict[str, Any] = {}
    for kind, src in sources.items():
        name, dst = f"{kind}.ckpt", out / f"{kind}.ckpt"
        meta = read_checkpoint(src, (kind,))["graspq"]
        recorded = (meta.get("dataset") or {}).get("config_hash")
        if data_hash is None:
            print(f"export: {_rel(data)}/manifest.json not found: using the hash {kind} records", flush=True)
        elif recorded != data_hash:
            raise StepError(f"export: {_rel(src)} was trained on a dataset of config hash {str(recorded)[:12]}, "
                            f"not {_rel(data)} ({str(data_hash)[:12]}); retrain it or pass the right --data")
        src_sha = sha256_file(src)
        prev = old.get(name) or {}
        stages = kind_runs(runs, kind)
        if (dst.is_file() and prev.get("source_sha256") == src_sha and prev.get("sha256") == sha256_file(dst)
                and prev.get("source_run") == _rel(stages[-1])):
            print(f"export: {_rel(dst)} is up to date with {_rel(src)}: skipped", flush=True)
            files[name] = prev
            continue
        print(f"export: {_rel(src)} -> {_rel(dst)}", flush=True)
        written = export_checkpoint(src, dst, max_bytes=MAX_BYTES)
        print(f"  {written['size_bytes'] / 1e6:.2f} MB (source {src.stat().st_size / 1e6:.2f} MB), "
              f"sha256 {written['sha256'][:16]}...", flush=True)
        files[name] = {"kind": kind, **written, "source_run": _rel(stages[-1]), "source_checkpoint": _rel(src),
                       "source_sha256": src_sha, "train_config": f"configs/train/{stages[-1].name}_pretrained.yaml",
                       **({"init_from_run": _rel(stages[-2]), "stages": [_rel(r) for r in stages]}
                          if len(stages) > 1 else {}),
                       "dataset": _rel(data), "dataset_config_hash": data_hash or recorded, **_train_time(stages)}
    manifest = {"format": MANIFEST_FORMAT, "version": __version__, "dataset_config": DATASET_CONFIG, "files": files}
    _write_json(out / MANIFEST, manifest)
    print(f"export: wrote {_rel(out / MANIFEST)}", flush=True)
    return manifest


def idle_priority() -> None:
    """Lower the calling process to the lowest CPU priority (``preexec_fn`` of a child, started before any thread):
    Linux's ``SCHED_IDLE``, which runs only on a core nothing else wants, else ``nice 19``. Children inherit it, and
    an unprivileged process cannot raise it back."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):  # not Linux
        with contextlib.suppress(OSError):
            os.nice(19)


class HeldoutJob:
    """The held-out dataset job, started in the background: its readers wait for it (thread-safe), and :meth:`stop`
    ends it when the step fails, so no second writer ever meets it in the same folder.

    ``idle``: at :func:`idle_priority`, so that it runs ahead of the evaluate step on the cores the earlier steps
    leave idle (the last trainers; the on-policy fine-tuning's one thread when that step runs). Its held-out data
    counts as there only once the job was waited for and succeeded (:meth:`ready`); a failed or stopped job raises
    in every :meth:`wait`."""

    def __init__(self, heldout: Path, runs: Path, workers: int, idle: bool = False) -> None:
        self.heldout, self.log, self.idle = heldout, runs / "eval" / "heldout_dataset.log", idle
        self._lock = threading.Lock()
        self._error: StepError | None = None  # kept once the job failed or was stopped
        cmd = [sys.executable, "-m", "dataset_gen", "--config", _rel(ROOT / HELDOUT_CONFIG), "--out", _rel(heldout),
               "--workers", str(max(1, workers)), "--resume"]
        self.log.parent.mkdir(parents=True, exist_ok=True)
        print(f"+ {shlex.join(cmd)} > {_rel(self.log)} &" + (" (idle priority)" if idle else ""), flush=True)
        with open(self.log, "a") as f:  # the child keeps its own descriptor
            self._proc: subprocess.Popen | None = subprocess.Popen(
                cmd, stdout=f, stderr=subprocess.STDOUT, preexec_fn=idle_priority if idle else None)

    def alive(self) -> bool:
        """Whether the job's process is still running (not exited, not stopped)."""
        proc = self._proc
        return proc is not None and proc.poll() is None

    def ready(self) -> bool:
        """Whether the job was waited for (or found ended) and succeeded: its held-out dataset is there."""
        return self._proc is None and self._error is None

    def _failed(self, what: str) -> StepError:
        return StepError(f"evaluate: the held-out dataset job {what} (see {_rel(self.log)}; rerun to resume)")

    def check(self) -> None:
        """Raise the job's StepError now if it already exited with a failure (between two steps)."""
        proc = self._proc
        if proc is not None and proc.poll() not in (None, 0):
            self.wait()

    def wait(self) -> None:
        """Wait for the job (the first call; later ones return at once); a failure or a stop is a StepError naming
        its log, raised to every caller."""
        with self._lock:
            proc = self._proc
            if proc is not None:
                print(f"evaluate: waiting for the held-out dataset job ({_rel(self.heldout)})", flush=True)
                rc = proc.wait()
                if rc and self._error is None:  # (the error before the process goes: ready() never sees a gap)
                    self._error = self._failed(f"failed with exit code {rc}")
                self._proc = None
            if self._error is not None:
                raise self._error

    def stop(self) -> None:
        """End the job if it still runs (the step failed elsewhere, or the job is restarted); what it wrote stays
        resumable, and its readers do not run."""
        proc = self._proc
        if proc is None:
            return
        running = proc.poll() is None
        if self._error is None and (running or proc.returncode):
            self._error = self._failed("was stopped" if running else f"failed with exit code {proc.returncode}")
        self._proc = None
        if running:
            proc.terminate()
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def exported_models(out: Path) -> dict[str, str]:
    """sha256 of each exported model in ``out`` (``<kind>.ckpt``), by kind: what an evaluation's marker records."""
    return {kind: sha256_file(out / f"{kind}.ckpt") for kind in KINDS if (out / f"{kind}.ckpt").is_file()}


def evaluated(runs: Path, e: Evaluation, models: dict[str, str] | None = None) -> bool:
    """Whether ``e`` finished in an earlier call (its ``RUNS/eval/<name>/pretrained_eval.json`` is there) and, with
    ``models`` (:func:`exported_models`), on those same files: a model exported anew since (an ``onpolicy`` step
    added to a finished root re-exports the evaluator) is evaluated again. A marker that records no models (written
    before they were recorded) counts as done."""
    path = runs / "eval" / e.name / EVAL_MARKER
    marker = read_json(path)
    if marker is None:  # missing (not done), or unreadable: there, so done, as before markers recorded models
        return path.is_file()
    return models is None or "models" not in marker or marker["models"] == models


def heldout_needed(heldout: Path, runs: Path, only: Sequence[str] | None = None,
                   models: dict[str, str] | None = None) -> bool:
    """Whether an evaluation still to run reads the held-out dataset and that dataset is not finished."""
    todo = [e for e in EVALUATIONS if (only is None or e.name in only) and not evaluated(runs, e, models)]
    return any(e.reads_heldout for e in todo) and not dataset_finished(heldout, ROOT / HELDOUT_CONFIG)


def step_evaluate(heldout: Path, runs: Path, out: Path, workers: int, only: Sequence[str] | None = None,
                  job: HeldoutJob | None = None) -> None:
    """Every evaluation of :data:`EVALUATIONS` (or those named in ``only``) into ``runs/eval/<name>``.

    With ``workers`` >= 2 two lanes run side by side (one process each, each evaluation logging to
    ``RUNS/eval/<name>/eval.log``), else one. A free lane takes the first evaluation not yet taken, in
    :data:`EVALUATIONS`' order, whose inputs are there; when every one left reads the unfinished held-out dataset
    it waits for that job. The job (``job``, from the earlier steps: used if it finished, restarted here at normal
    priority if it still runs at idle priority; else started here) runs with ``workers - 1`` workers, at least one,
    in the place of the second lane until it ends (with one lane, beside it). Its readers run only once it
    succeeded. When an evaluation or the job fails, or the step is interrupted, the job is stopped, no lane starts
    another evaluation, and the step raises once the running ones ended.
    """
    chosen = [e for e in EVALUATIONS if only is None or e.name in only]
    if job is not None and job.idle and job.alive():  # still at idle priority: any other load could starve it
        print("evaluate: restarting the held-out dataset job at normal priority (--resume keeps what it wrote)",
              flush=True)
        job.stop()
        job = None
    if job is not None and not job.alive():
        job.wait()  # it finished before this step (its failure is this step's)
    models = exported_models(out)
    if (job is None or not job.ready()) and heldout_needed(heldout, runs, only, models):
        job = HeldoutJob(heldout, runs, workers - 1)
    pending = []
    for e in chosen:
        if evaluated(runs, e, models):
            print(f"evaluate: {_rel(runs / 'eval' / e.name)} is done: skipped", flush=True)
        else:
            pending.append(e)
    n_lanes = max(1, min(2 if workers >= 2 else 1, len(pending)))
    log_each = n_lanes > 1
    errors: list[BaseException] = []  # the first failure (a lane's, or the held-out job's)
    lock = threading.Lock()

    def take() -> Evaluation | None:
        """The next evaluation to run (waiting for the held-out job when only its readers are left), or None."""
        while True:
            with lock:
                if errors or not pending:
                    return None
                heldout_ready = job is None or job.ready()
                ready = [e for e in pending if heldout_ready or not e.reads_heldout]
                if ready:
                    pending.remove(ready[0])
                    return ready[0]
            assert job is not None  # every evaluation left reads the held-out dataset
            job.wait()  # raises when the job failed or was stopped: no reader runs then

    def evaluate(e: Evaluation) -> None:
        dest = runs / "eval" / e.name
        paths = e.overrides(out, heldout)
        log = dest / "eval.log" if log_each else None
        t0 = time.time()
        rc = run_command([sys.executable, _rel(ROOT / "eval.py"), "--config", _rel(ROOT / e.config), *e.extra,
                          *paths, f"out={_rel(dest)}"], log=log)
        if rc:
            raise StepError(f"evaluate: {e.name} failed with exit code {rc}" + (f" (see {_rel(log)})" if log else ""))
        dest.mkdir(parents=True, exist_ok=True)
        _write_json(dest / EVAL_MARKER, {"config": e.config, "overrides": [*e.extra, *paths],
                                         "wall_s": round(time.time() - t0, 1), "models": models})

    def fail(exc: BaseException) -> None:
        with lock:
            if not errors:
                errors.append(exc)
        if job is not None:
            job.stop()  # a lane waiting for it then finds the step failed

    def run_lane(k: int) -> None:
        try:
            if job is not None and k == n_lanes - 1 and n_lanes > 1:
                job.wait()  # the job's workers take this lane's place while it runs
            while (e := take()) is not None:
                evaluate(e)
        except BaseException as exc:  # noqa: BLE001 - re-raised by the step below, first failure first
            fail(exc)

    try:
        try:
            with ThreadPoolExecutor(n_lanes) as pool:
                for k in range(n_lanes):
                    pool.submit(run_lane, k)
        except BaseException as exc:  # Ctrl-C or SIGTERM in this thread: no lane starts another evaluation
            fail(exc)
            raise
        if errors:
            raise errors[0]
        if job is not None:
            job.wait()
    finally:
        if job is not None:
            job.stop()


@dataclass(frozen=True)
class RecipePaths:
    """The recipe's folders (:func:`recipe_paths`)."""

    data: Path
    runs: Path
    out: Path
    onpolicy_table: Path
    heldout: Path
    root: Path | None = None  # --root / $GRASPQ_RECIPE_ROOT when given


def recipe_paths(args: argparse.Namespace) -> RecipePaths:
    """The recipe's folders: each given flag as it is; the others under ``--root`` (else ``$GRASPQ_RECIPE_ROOT``),
    the exported models included (``ROOT/pretrained``), so that a run with a root never touches the shipped
    ``pretrained/``; without a root, under the working directory, and ``--out`` is ``pretrained/`` (or
    ``$GRASPQ_PRETRAINED_DIR``)."""
    given = args.root or os.environ.get(ROOT_ENV)
    root = Path(given).expanduser() if given else Path(".")
    out_default = root / "pretrained" if given else pretrained_dir()
    root_given = root if given else None

    def pick(flag: str | None, default: Path) -> Path:
        return Path(flag).expanduser() if flag else default

    return RecipePaths(data=pick(args.data, root / "data/pretrained"), runs=pick(args.runs, root / "runs/pretrained"),
                       out=pick(args.out, out_default),
                       onpolicy_table=pick(args.onpolicy_table, root / "data/onpolicy_table"),
                       heldout=pick(args.heldout, root / "data/heldout"), root=root_given)


@contextlib.contextmanager
def timed_step(runs: Path, step: str) -> Iterator[None]:
    """Record one call of ``step`` in ``RUNS/recipe.json`` when it ends, successful or not (``ok``), with its wall
    time and the commit it ran from; the machine goes to ``RUNS/environment.json``. The card sums the calls."""
    t0, ok = time.time(), False
    try:
        yield
        ok = True
    finally:
        runs.mkdir(parents=True, exist_ok=True)
        rec = read_json(runs / RECIPE_RECORD) or {}
        calls = rec.get("steps") if isinstance(rec.get("steps"), list) else []
        calls.append({"step": step, "wall_s": round(time.time() - t0, 1), "ok": ok, **git_state(ROOT),
                      "ended": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        _write_json(runs / RECIPE_RECORD, {**rec, "steps": calls})
        record_environment(runs)


CACHE_ENV = "GRASPQ_CACHE_DIR"  # dataset_gen.sim.decompose.default_cache_dir: the convex decompositions' disk cache


@contextlib.contextmanager
def root_cache(root: Path | None, runs: Path, record: bool = True) -> Iterator[Path]:
    """With a root and no ``$GRASPQ_CACHE_DIR``, keep the convex decompositions in ``ROOT/cache`` while the recipe
    runs (the steps' subprocesses inherit it; the variable is restored afterwards), so that a run from an empty root
    computes them in its own time, as a fresh machine does, instead of reading a cache filled by earlier work.
    A run's first call, when it ``record``s (it runs the dataset step), writes the cache folder and how many
    decompositions it held to ``RUNS/recipe.json`` (``cache``; the card prints them). Yields the cache folder."""
    before = os.environ.get(CACHE_ENV)
    if root is not None and not before:
        os.environ[CACHE_ENV] = str(root / "cache")
    try:
        folder = default_cache_dir()
        rec = read_json(runs / RECIPE_RECORD) or {}
        if record and "cache" not in rec and not rec.get("steps"):
            held = len(list(folder.glob("*.obj"))) if folder.is_dir() else 0
            runs.mkdir(parents=True, exist_ok=True)
            _write_json(runs / RECIPE_RECORD, {**rec, "cache": {"dir": str(folder), "decompositions_at_start": held}})
        yield folder
    finally:
        if before is None:
            os.environ.pop(CACHE_ENV, None)
        else:
            os.environ[CACHE_ENV] = before


def train_step(kinds: Sequence[str], data: Path, runs: Path, sequential: bool) -> None:
    """Train ``kinds``: one after the other, or side by side (one thread each, each logging to its run's train.log)."""
    if sequential or len(kinds) < 2:
        for kind in kinds:
            print(f"\n=== pretrained: {kind} ===", flush=True)
            step_train(kind, data, runs)
        return
    print(f"\n=== pretrained: {', '.join(kinds)} side by side ===", flush=True)
    with ThreadPoolExecutor(len(kinds)) as pool:
        for fut in [pool.submit(step_train, kind, data, runs, True) for kind in kinds]:
            fut.result()  # the first failure raises its StepError (the others finish first)


def run_steps(args: argparse.Namespace, p: RecipePaths, steps: Sequence[str], only: tuple[str, ...]) -> None:
    """The asked steps in the recipe's order, each timed into ``RUNS/recipe.json``.

    When the evaluate step will need the held-out dataset, steps run before it and ``--workers`` >= 2, that
    dataset's job starts first, at idle priority with ``--workers`` workers (:class:`HeldoutJob`); it is checked after
    each step (a failure ends the run there), handed to the evaluate step, and stopped (resumable) if a step fails or
    the run is interrupted first."""
    early = [s for s in steps if s in ("dataset", *KINDS, "onpolicy")]
    job = (HeldoutJob(p.heldout, p.runs, args.workers, idle=True)
           if "evaluate" in steps and early and args.workers >= 2 and heldout_needed(p.heldout, p.runs, only)
           else None)
    try:
        _run_steps(args, p, steps, only, job)
    finally:
        if job is not None:
            job.stop()


def _run_steps(args: argparse.Namespace, p: RecipePaths, steps: Sequence[str], only: tuple[str, ...],
               job: HeldoutJob | None) -> None:
    check_job = job.check if job is not None else lambda: None  # after each early step: a failed job says so now
    if "dataset" in steps:
        print("\n=== pretrained: dataset ===", flush=True)
        with timed_step(p.runs, "dataset"):
            step_dataset(p.data, args.workers)
        check_job()
    kinds = [s for s in steps if s in KINDS]
    if kinds and not (p.data / "manifest.json").is_file():
        raise StepError(f"{kinds[0]}: no dataset in {_rel(p.data)} (run the dataset step, or pass --data)")
    if kinds:
        with timed_step(p.runs, "train"):
            train_step(kinds, p.data, p.runs, args.sequential)
        check_job()
    if "onpolicy" in steps:
        print("\n=== pretrained: onpolicy (mine the planner's candidates, fine-tune the evaluator) ===", flush=True)
        with timed_step(p.runs, "onpolicy"):
            step_onpolicy(p.data, [p.onpolicy_table], p.runs, args.workers)
        check_job()
    if "export" in steps:
        print("\n=== pretrained: export ===", flush=True)
        with timed_step(p.runs, "export"):
            step_export(p.data, p.runs, p.out)
    if "evaluate" in steps:
        print("\n=== pretrained: evaluate ===", flush=True)
        with timed_step(p.runs, "evaluate"):
            step_evaluate(p.heldout, p.runs, p.out, args.workers, only, job)
    if "card" in steps:
        print("\n=== pretrained: card ===", flush=True)
        print(f"card: wrote {_rel(write_card(p.out, p.runs, p.data, p.heldout))}", flush=True)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Inside, ``kill PID`` raises KeyboardInterrupt as Ctrl-C does, so that every ``finally`` runs (the background
    held-out job is stopped, not left writing); the previous handler after. Main thread only (else a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the asked steps; returns 0, 2 with one line on stderr when a step cannot run or fails, 130 when
    interrupted (Ctrl-C or SIGTERM: what the steps wrote resumes)."""
    args = make_parser().parse_args(argv)
    p = recipe_paths(args)
    try:
        steps = _steps(args.steps, args.skip_dataset)
        only = _evaluations(args.evaluations)
        with sigterm_as_interrupt(), root_cache(p.root, p.runs, record="dataset" in steps):
            run_steps(args, p, steps, only)
    except (StepError, ValueError) as exc:  # ValueError: CheckpointError, ConfigError from the steps' readers
        print(f"scripts.pretrained: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("scripts.pretrained: interrupted; the same command resumes", file=sys.stderr)
        return 130
    print(f"\npretrained: done ({', '.join(steps)}); models in {_rel(p.out)}/", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
