"""``simbench train wamflow``: train the WAM-Flow model (or its AR twin) on a scene cache's expert scenes.

Objective ``dfm`` (WAM-Flow §3, wamflow.md §4.2 and §10), two stages over one AdamW run:

1. ``--stage1-steps``: the numeric embeddings, the head and the backbone learn with cross-entropy on x_1 given
   x_t at t = 0 (the path is uniform there, so it needs no metric yet: x_t is uniform over the numeric slice),
   plus ``--num-weight`` x the triplet-margin loss L_num (margin 0.05) with ``--embedding metric``; CE alone
   with ``--embedding plain`` (the ablation: the table then starts value-blind, N(0, 1/dim) per element,
   instead of the smooth initialisation, as a plain learned embedding would).
2. ``--steps`` (SFT): the numeric table is frozen (it is the metric; WAM-Flow's ``train_llm_emb: false``);
   t ~ U[0, 1 - 0.001) per sample, x_t ~ MetricPath.sample(x_1, t), CE on x_1 at the 16 answer positions.

Objective ``ar``: teacher-forced next-token CE on the same data with the same backbone, for stage1 + steps
steps, the whole model trained throughout (no path, no L_num, no frozen phase): the same optimizer steps and
samples as the DFM run it is compared with.

AdamW (betas 0.9, 0.95; weight decay 0.05 on matrices), gradient-norm clip 1.0, linear warm-up then cosine to
10% of ``--lr`` over all steps (:mod:`policies.wamflow.optimization`). Every random draw of step s comes from
generators seeded by (seed, s), so a run is a pure function of its settings and ``--resume`` continues bit-exactly
(same ``--threads``: torch's CPU reductions may round differently with another thread count).

On-policy data (DAgger, Ross et al. 2011): ``--extra-cache DIR`` adds a cache built with ``simbench cache build
--driver wamflow``, the states the policy itself reaches in closed loop, each labelled with PDM-Closed's plan from
that state (the expert cannot be asked what it would do from a state it never drove into); ``--init CHECKPOINT``
starts from a trained model's weights, so one round is ``--init`` the shipped model, ``--stage1-steps 0``, a
fine-tuning run on both caches. Validation stays on ``--cache``'s held-out scenarios (expert states, human labels).
``--perturbed-copies K`` instead keeps the expert as the one teacher: K copies of every scene with the ego moved off
its logged state, labelled with a recovery to the human future (:mod:`policies.wamflow.perturbation`); the shipped
checkpoints are the base runs fine-tuned so (docs/wamflow.md, "Closed-loop fine-tuning").

Writes into ``--out``: ``model.safetensors`` + ``config.json`` (the checkpoint the policy loads, every
``--checkpoint-every`` steps and at the end), ``trainer_state.safetensors`` (for ``--resume``), ``curves.csv`` and
``curves.png``. Validation every ``--val-every`` steps: open-loop PDMS and L2 of ``--val-scenes`` held-out scenes
(:mod:`policies.wamflow.validation`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from policies.wamflow import curves
from policies.wamflow.checkpoint import CONFIG, CheckpointError, load_checkpoint, save_checkpoint
from policies.wamflow.data import (
    DataError,
    FeatureConfig,
    TrainingSet,
    combine,
    load_training_set,
    open_cache,
    slowing_rows,
    validation_mask,
)
from policies.wamflow.model import ModelConfig, WamFlowModel, num_parameters
from policies.wamflow.optimization import Recipe, freeze_table, make_ema, make_optimizer, prepare_model, train_step
from policies.wamflow.perturbation import Perturbations
from policies.wamflow.trainer_state import (
    STATE_FILE,
    ResumeError,
    TrainerState,
    read_state,
    refuse_other_settings,
    restore,
    save_state,
)
from policies.wamflow.validation import Validator

#: The flags that shape the weights: a --resume with any of them different is refused, naming it.
WEIGHT_SETTINGS = ("objective", "embedding", "stage1_steps", "steps", "batch_size", "lr", "warmup", "num_weight",
                   "seed", "val_fraction", "d_model", "layers", "heads", "embed_dim", "raster_size",
                   "raster_resolution", "patch", "agent_past", "agent_margin", "route_points", "route_spacing", "init",
                   "targets", "perturbed_copies", "slowing_weight", "ema")
MODEL_SETTINGS = ("objective", "d_model", "layers", "heads", "embed_dim", "raster_size", "raster_resolution", "patch",
                  "agent_past", "agent_margin", "route_points", "route_spacing")
AGENT_PAST = 10  # frames: the past-boxes channel of a new training, 1 s before t0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simbench train wamflow", description=__doc__.split("\n\n")[0])
    p.add_argument("--cache", required=True, type=Path, help="a scene cache built by 'simbench cache build' (stage-1 scenes)")
    p.add_argument("--extra-cache", action="append", default=[], type=Path, metavar="DIR", dest="extra_cache",
                   help="another scene cache to train on (repeatable), e.g. an on-policy one built with "
                   "'simbench cache build --driver wamflow', whose scenes train on their reference plans; "
                   "validation stays on --cache")
    p.add_argument("--targets", choices=("log", "reference"), default="log",
                   help="'log': the human future of an expert cache's scenes, the reference plan of an on-policy "
                   "cache's; 'reference': every scene's reference plan (PDM-Closed's), one teacher for all")
    p.add_argument("--perturbed-copies", type=_count, default=0, metavar="K",
                   help="also train on K perturbed copies of every --cache scene (the ego shifted, turned and sped "
                   "up or slowed, labelled with a recovery to the human future; policies/wamflow/perturbation.py)")
    p.add_argument("--init", type=Path, default=None, metavar="CHECKPOINT",
                   help="start from this checkpoint's weights (its model config; the size flags are ignored): "
                   "fine-tuning, e.g. a DAgger round with --stage1-steps 0")
    p.add_argument("--out", required=True, type=Path, help="the checkpoint folder (model.safetensors + config.json, curves)")
    p.add_argument("--objective", choices=("dfm", "ar"), default="dfm")
    p.add_argument("--embedding", choices=("metric", "plain"), default="metric",
                   help="metric: stage 1 with CE + triplet L_num; plain: CE only, value-blind initial table (ablation)")
    p.add_argument("--stage1-steps", type=_count, default=600, help="embedding stage steps (dfm)")
    p.add_argument("--steps", type=_count, default=2400, help="SFT steps (dfm); ar trains stage1-steps + steps")
    p.add_argument("--batch-size", type=_positive, default=64)
    p.add_argument("--lr", type=_positive_float, default=1e-3, help="peak learning rate")
    p.add_argument("--warmup", type=_count, default=200, help="linear warm-up steps")
    p.add_argument("--num-weight", type=_nonnegative_float, default=1.0, help="weight of L_num in stage 1 (paper: 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ema", type=_decay, default=0.0, metavar="DECAY",
                   help="keep an exponential moving average of the weights (decay per step, e.g. 0.999), validate it "
                        "and write it as the checkpoint (the raw weights stay in the trainer state); 0 = none")
    p.add_argument("--val-fraction", type=float, default=0.1, help="share of scenarios held out for validation")
    p.add_argument("--checkpoint-every", type=_positive, default=250, metavar="N")
    p.add_argument("--val-every", type=_positive, default=250, metavar="K")
    p.add_argument("--val-scenes", type=_count, default=64, metavar="M", help="held-out scenes scored per validation")
    p.add_argument("--val-steps", type=_positive, default=5, metavar="n", help="sampler steps for validation plans")
    p.add_argument("--log-every", type=_positive, default=25, help="steps per curves.csv row")
    p.add_argument("--threads", type=_count, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--workers", type=_count, default=2, help="processes computing features on a first run")
    p.add_argument("--features", type=Path, default=None, help="features folder (default: CACHE/wamflow-features)")
    p.add_argument("--max-minutes", type=_positive_float, default=None, help="stop and checkpoint after this wall time")
    p.add_argument("--stop-at", type=_positive, default=None, metavar="STEP",
                   help="stop and checkpoint after this step (as a spent --max-minutes); --resume continues")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    defaults = ModelConfig()
    for name in ("d_model", "layers", "heads", "embed_dim", "raster_size", "patch"):
        p.add_argument("--" + name.replace("_", "-"), type=_positive, default=getattr(defaults, name))
    p.add_argument("--raster-resolution", type=_positive_float, default=defaults.raster_resolution, help="m per cell")
    p.add_argument("--agent-past", type=_count, default=AGENT_PAST, metavar="FRAMES",
                   help=f"a raster channel of the agents' boxes this many 0.1 s frames before t0 (0 = none; "
                        f"default {AGENT_PAST}: 1 s, so that the model can tell a parked car from a moving one)")
    p.add_argument("--agent-margin", type=_nonnegative_float, default=0.0, metavar="M",
                   help="grow every agent box by M metres on each side in the raster (0.5 at 1 m cells: every cell a "
                        "box overlaps, so that bicycles and pedestrians, narrower than a cell, are drawn; default 0, "
                        "as the shipped checkpoints were trained)")
    p.add_argument("--slowing-weight", type=_positive, default=1, metavar="K",
                   help="train on every scene whose human future slows down (policies/wamflow/data.py: slowing_rows) K "
                        "times per epoch: most scenes cruise, and the closed loop fails where the ego must brake")
    p.add_argument("--route-points", type=_count, default=0, metavar="R",
                   help="R points of the route centreline ahead of the ego as context tokens, at full precision "
                        "(the 1-m raster shows the lane only to the cell); 0 = none")
    p.add_argument("--route-spacing", type=_positive_float, default=defaults.route_spacing, metavar="M",
                   help="metres between the route points, from the ego's projection on the route")
    return p


class UsageError(ValueError):
    """Settings that cannot train (a model config that does not fit, no steps at all)."""


@dataclass
class Run:
    """What the loop needs: settings, data, model, optimizer and where to write."""

    args: argparse.Namespace
    recipe: Recipe
    settings: dict
    train: TrainingSet
    train_rows: np.ndarray
    held_out: list[str]  # the validation scenarios
    validator: Validator | None
    model: WamFlowModel
    optimizer: torch.optim.AdamW
    init_record: dict | None = None  # --init's checkpoint: path, weights sha256, its steps and git revision
    ema: torch.nn.Module | None = None  # --ema's AveragedModel (its .module is what is validated and written)
    step: int = 0
    wall_s: float = 0.0
    last: dict = field(default_factory=dict)

    @property
    def total(self) -> int:
        return self.recipe.total

    @property
    def shipped(self) -> WamFlowModel:
        """The weights validated and written as the checkpoint: the moving average with --ema, else the model's."""
        return self.model if self.ema is None else self.ema.module


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # argparse already printed the usage error
        return int(e.code or 0)
    deterministic = torch.utils.deterministic
    previous = (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(), deterministic.fill_uninitialized_memory)
    try:
        if args.threads:
            torch.set_num_threads(args.threads)
        torch.use_deterministic_algorithms(True)
        deterministic.fill_uninitialized_memory = False  # NaN-filling every new tensor costs ~10% and guards no op we use
        return _train(args)
    except (DataError, ResumeError, UsageError, CheckpointError) as e:
        print(f"simbench train wamflow: {e}", file=sys.stderr)
        return 2
    finally:
        torch.set_num_threads(previous[0])
        torch.use_deterministic_algorithms(previous[1])
        deterministic.fill_uninitialized_memory = previous[2]


def _train(args: argparse.Namespace) -> int:
    started = time.monotonic()
    init, init_config = load_checkpoint(args.init) if args.init else (None, None)
    config = init.config if init is not None else _model_config(args)
    if init is not None and config.objective != args.objective:
        raise UsageError(f"--init {args.init}: a {config.objective!r} checkpoint, not --objective {args.objective!r}")
    cache = open_cache(args.cache)
    extras = [open_cache(folder) for folder in args.extra_cache]
    _check_out(Path(args.out), args.resume)
    sets = []
    with _progress() as progress:
        for c in [cache, *extras]:
            task = progress.add_task("features", total=None, info=str(c.folder))
            # an extra cache's features live in its own folder unless --features names one for all
            sets.append(load_training_set(c.folder, FeatureConfig.of(config), args.features, args.workers,
                                          lambda done, total, task=task: progress.update(task, completed=done, total=total),
                                          target="reference" if args.targets == "reference" else None))
            progress.remove_task(task)
        if args.perturbed_copies:
            task = progress.add_task("perturbed copies", total=None, info=str(cache.folder))
            sets.append(load_training_set(cache.folder, FeatureConfig.of(config), args.features, args.workers,
                                          lambda done, total, task=task: progress.update(task, completed=done, total=total),
                                          perturbations=Perturbations(copies=args.perturbed_copies, seed=args.seed)))
            progress.remove_task(task)
    data = combine(sets)
    run = _setup(args, config, data, cache, primary_rows=len(sets[0]), init=init)
    if init_config is not None:  # the folder may be overwritten later (a fine-tuned default replaces its base)
        run.init_record = {"path": str(args.init), "weights_sha256": init_config["weights_sha256"],
                           "steps": init_config.get("steps"), "git_revision": init_config.get("git_revision")}
    print(_describe(run), file=sys.stderr)
    if run.step >= run.total:
        print(f"{args.out}: already trained {run.step} steps; checkpoint rewritten", file=sys.stderr)
        _checkpoint(run, 0.0)
        return 0
    stopped = _loop(run, started)
    if stopped:
        print(f"stopped at step {run.step} of {run.total}; continue with --resume", file=sys.stderr)
    return 0


def _setup(args, config: ModelConfig, data: TrainingSet, cache, primary_rows: int | None = None,
           init: WamFlowModel | None = None) -> Run:
    """The run: model (from ``init``'s weights where given), optimizer, split and validator. Rows from
    ``primary_rows`` on belong to extra caches: trained on, held out by scenario like the rest, never validated
    on (the validator loads its scenes from ``cache``)."""
    out, recipe = Path(args.out), _recipe(args)
    settings = {k: getattr(args, k) for k in WEIGHT_SETTINGS}
    settings |= {k: getattr(config, k) for k in MODEL_SETTINGS}  # with --init, the checkpoint's, not the flags'
    if not settings["route_points"]:  # as the runs before route points recorded them: --resume still matches
        del settings["route_points"], settings["route_spacing"]
    # None for the defaults, so that a run recorded before these flags existed still resumes
    settings["init"] = str(args.init) if args.init else None
    settings["targets"] = None if args.targets == "log" else args.targets
    settings["perturbed_copies"] = args.perturbed_copies or None
    settings["slowing_weight"] = None if args.slowing_weight == 1 else args.slowing_weight
    settings["ema"] = args.ema or None
    state = None
    if args.resume:
        state, tensors, groups = read_state(out)
        refuse_other_settings(out, state, data.data_hash, settings)
    held = _held_out(args, data, state)
    train_rows = np.flatnonzero(~held)
    if not len(train_rows):
        raise DataError(f"{cache.folder}: no training scenes left after holding out --val-fraction {args.val_fraction}")
    if args.slowing_weight > 1:  # each slowing scene k times in every epoch's permutation
        slow = train_rows[slowing_rows(data)[train_rows]]
        train_rows = np.sort(np.concatenate([train_rows] + [slow] * (args.slowing_weight - 1)))
    torch.manual_seed(args.seed)
    model = WamFlowModel(config)
    if init is not None:
        model.load_state_dict(init.state_dict())
    else:
        prepare_model(model, recipe)
    optimizer = make_optimizer(model, args.lr)
    primary = held & (np.arange(len(data)) < (len(data) if primary_rows is None else primary_rows))
    validator = Validator.build(cache, data, np.flatnonzero(primary), args.val_scenes, args.val_steps, args.seed)
    held_out = sorted(set(data.scenario_ids[held].tolist()))
    run = Run(args, recipe, settings, data, train_rows, held_out, validator, model, optimizer)
    run.ema = make_ema(model, args.ema)
    if state is not None:
        if recipe.stage(state.step) == "sft":
            freeze_table(model)
        restore(tensors, groups, model, optimizer, run.ema)
        run.step, run.wall_s, run.last = state.step, state.wall_s, state.info
        curves.truncate_after(out / curves.CURVES_CSV, state.step)
    out.mkdir(parents=True, exist_ok=True)
    return run


def _held_out(args, data: TrainingSet, state: TrainerState | None) -> np.ndarray:
    """(N,) bool: the validation rows: a resumed run's recorded scenarios, else ``validation_mask``'s. A state that
    predates the record is checked against the training-scene count its checkpoint wrote."""
    if state is not None and state.held_out is not None:
        return np.isin(data.scenario_ids, np.array(state.held_out, dtype=data.scenario_ids.dtype))
    held = validation_mask(data.scenario_ids, args.val_fraction)
    if state is not None:
        try:
            recorded = json.loads((Path(args.out) / CONFIG).read_text())["trained"]["data"]["train_scenes"]
        except (OSError, ValueError, KeyError, TypeError):
            recorded = None
        if recorded is not None and recorded != int((~held).sum()):
            raise ResumeError(f"--resume: {args.out} trained on {recorded} scenes, this version's validation split leaves "
                              f"{int((~held).sum())} (the held-out rule changed); start a new run in another --out")
    return held


def _check_out(out: Path, resume: bool) -> None:
    if resume:
        if not (out / STATE_FILE).is_file():
            raise ResumeError(f"--resume: {out / STATE_FILE} is missing: {out} holds no run to resume (drop --resume)")
    elif (out / STATE_FILE).exists() or (out / CONFIG).exists():
        raise ResumeError(f"{out} already holds a checkpoint; pass --resume to continue its run, or choose another --out")


def _loop(run: Run, started: float) -> bool:
    """Train from ``run.step`` to ``run.total``; True when --max-minutes stopped it first."""
    args, out = run.args, Path(run.args.out)
    window, window_time, session_start = [], 0.0, time.monotonic()
    with _progress() as progress:
        task = progress.add_task(run.recipe.stage(run.step), total=run.total, completed=run.step, info="")
        while run.step < run.total:
            t0 = time.perf_counter()
            window.append(train_step(run.model, run.optimizer, run.train, run.train_rows, run.recipe, run.step))
            if run.ema is not None:
                run.ema.update_parameters(run.model)
            window_time += time.perf_counter() - t0
            run.step += 1
            out_of_time = (args.max_minutes is not None and time.monotonic() - started > 60 * args.max_minutes) or (
                args.stop_at is not None and run.step >= args.stop_at)
            due_val = run.validator is not None and (run.step % args.val_every == 0 or run.step == run.total)
            due_save = run.step % args.checkpoint_every == 0 or run.step == run.total or out_of_time
            stage_end = run.recipe.stage(run.step) != run.recipe.stage(run.step - 1)
            if due_save or due_val or stage_end or run.step % args.log_every == 0:
                row = _row(run, window, window_time)
                if due_val:
                    row["val_pdms"], row["val_l2"] = run.validator.evaluate(run.shipped)
                    run.last |= {"val_pdms": row["val_pdms"], "val_l2": row["val_l2"], "val_step": run.step}
                curves.append_row(out / curves.CURVES_CSV, row)
                run.last |= {k: row[k] for k in ("loss", "ce", "l_num") if row.get(k) is not None}
                progress.update(task, completed=run.step, description=row["stage"], info=_info(row))
                window, window_time = [], 0.0
            if due_save:
                _checkpoint(run, time.monotonic() - session_start)
            if out_of_time:
                return run.step < run.total
    return False


def _model_config(args) -> ModelConfig:
    try:
        return ModelConfig(objective=args.objective, d_model=args.d_model, layers=args.layers, heads=args.heads,
                           embed_dim=args.embed_dim, raster_size=args.raster_size,
                           raster_resolution=args.raster_resolution, patch=args.patch, agent_past=args.agent_past,
                           agent_margin=args.agent_margin, route_points=args.route_points,
                           route_spacing=args.route_spacing)
    except ValueError as e:
        raise UsageError(f"model size flags: {e}") from None


def _recipe(args) -> Recipe:
    if args.stage1_steps + args.steps < 1:
        raise UsageError("--stage1-steps + --steps: expected at least 1 step in all, got 0")
    return Recipe(args.objective, args.embedding, args.stage1_steps, args.steps, args.batch_size, args.lr, args.warmup,
                  args.num_weight, args.seed)


def _row(run: Run, window: list[dict], seconds: float) -> dict:
    mean = {k: sum(w[k] for w in window) / len(window) for k in window[0]}
    samples = len(window) * run.args.batch_size
    last = run.step - 1
    return {"step": run.step, "stage": run.recipe.stage(last), "lr": run.recipe.lr_at(last),
            "samples_per_s": samples / seconds if seconds > 0 else None, **mean}


def _checkpoint(run: Run, session_s: float) -> None:
    out = Path(run.args.out)
    wall = run.wall_s + session_s
    state = TrainerState(run.step, wall, run.train.data_hash, run.settings, run.last, run.held_out)
    save_state(out, state, run.model, run.optimizer, run.ema)
    save_checkpoint(out, run.shipped, _meta(run, wall))
    curves.plot_curves(out / curves.CURVES_CSV, out / curves.CURVES_PNG)


def _meta(run: Run, wall_s: float) -> dict:
    a, data = run.args, run.train
    scenes = _train_scenes(run)
    held = len(data) - scenes
    return {
        "data_hash": data.data_hash,
        "git_revision": git_revision(),
        "steps": run.step,
        "objective": a.objective,
        "embedding": a.embedding if a.objective == "dfm" else "plain",
        "trained": {
            "command": "simbench train wamflow " + " ".join(_flags(a)),
            "settings": run.settings,
            "total_steps": run.total,
            "wall_s": round(wall_s, 1),
            "machine": machine(run.args.threads),
            "parameters": num_parameters(run.model),
            "init": run.init_record,
            "ema": run.args.ema or None,
            "data": {"cache": str(a.cache), "extra_caches": [str(c) for c in a.extra_cache], "scenes": len(data),
                     "train_scenes": scenes, "val_scenes": held, "train_rows_per_epoch": len(run.train_rows),
                     "target_values_clipped": int(data.target_clipped.sum()),
                     "scenes_with_clipped_targets": int((data.target_clipped > 0).sum()),
                     "ego_values_clipped": data.input_clipped},
            "final": run.last,
        },
    }


def git_revision() -> str:
    """``git rev-parse HEAD`` of the repository this file is in, or "unknown"."""
    try:
        done = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                              text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else "unknown"


def machine(threads: int) -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "torch": torch.__version__,
            "threads": threads or torch.get_num_threads()}


def _flags(args) -> list[str]:
    """The run's flags as a command line: repeatable ones once per value; with --init, no model-size flags (the
    checkpoint's config decides them, and the recorded settings hold its values)."""
    skip = {"resume"} | (set(MODEL_SETTINGS) - {"objective"} if args.init else set())
    out = []
    for k, v in vars(args).items():
        if k in skip or v is None:
            continue
        for value in v if isinstance(v, list) else [v]:
            out.append(f"--{k.replace('_', '-')} {value}")
    return out


def _train_scenes(run: Run) -> int:
    """How many distinct scenes are trained on (``--slowing-weight`` repeats rows in ``train_rows``)."""
    return len(np.unique(run.train_rows))


def _describe(run: Run) -> str:
    data, scenes = run.train, _train_scenes(run)
    val = f"{len(data) - scenes} scenes held out by scenario" + (
        f", {len(run.validator)} scored every {run.args.val_every} steps" if run.validator else "")
    repeats = f" ({len(run.train_rows)} rows an epoch with --slowing-weight)" if len(run.train_rows) > scenes else ""
    return (f"wamflow {run.args.objective}: {num_parameters(run.model):,} parameters; {scenes} training scenes{repeats}, "
            f"{val}; {data.clip_report()}; step {run.step} of {run.total}")


def _info(row: dict) -> str:
    parts = [f"loss {row['loss']:.3f}"]
    if row.get("samples_per_s"):
        parts.append(f"{row['samples_per_s']:.0f} samples/s")
    if row.get("val_pdms") is not None:
        parts.append(f"val PDMS {row['val_pdms']:.3f}")
    return "  ".join(parts)


def _progress():
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), transient=False)


def _count(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return value


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def _decay(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and 0 <= value < 1):
        raise argparse.ArgumentTypeError(f"expected a decay in [0, 1), got {text}")
    return value


def _nonnegative_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


__all__ = ["WEIGHT_SETTINGS", "build_parser", "git_revision", "machine", "main"]
