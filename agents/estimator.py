"""``vsenvs fit-estimator``: record episodes of an environment in the agent-estimation mode under a mix of analytic
motions, and fit the recurrent estimator of the ``learned-estimator`` baseline (:mod:`baselines.learned`) to them.

```
vsenvs fit-estimator --env vsenvs/PointDepth-v0 --episodes 300 --motions active-sfm,constant-velocity,random \\
    --env-kwargs robot=free --epochs 40 --out runs/pd-estimator
vsenvs fit-estimator --out runs/pd-estimator --resume        # continue an interrupted run to its --epochs
vsenvs bench --env vsenvs/PointDepth-v0 --env-kwargs estimator=agent robot=free \\
    --policies "active-sfm;learned-estimator:model=runs/pd-estimator,motion=active-sfm" --out runs/pd-bench
```

**The data.** Training episode i resets with ``seed = data_seed + i`` (``--data-seed``, default 100000: apart from the
evaluation seeds 1000, 1001, ... of ``vsenvs bench``) and moves with motion ``motions[i % len(motions)]`` (round
robin: an equal share each), a baseline spec of :data:`baselines.BASELINES` (``active`` is the environment's first
default law, ``active-sfm`` on the point, sphere, cylinder and plane environments); a stochastic law draws from
that seed. The environment is made with ``estimator="agent"`` and the run's ``--env-kwargs``. Step k records the
observation the prediction of step k is made from (the reset's for k = 0, then the observation the step before
returned) and its target, ``info["prediction"]["target"]`` of step k (the true value at the start of step k, which
the info of step k reports with the prediction's score). The prediction
slot of the recording's actions holds the bound of the prediction space farthest from the last target known, so that no
recorded episode ends on the success of its prediction: every episode runs to its time limit or to the loss of the
target, and the data covers the whole episode an estimator will be evaluated on. The prediction changes nothing else
(the observation and the motion do not read it).

**The network and the loss.** :class:`baselines.estimator_net.EstimatorNet` (a GRU of ``--layers`` x ``--hidden``
and a linear read-out) reads :func:`baselines.learned.step_input` of every step, standardised with the training
episodes' mean and standard deviation, and outputs the standardised transformed target
(:func:`baselines.learned.encode_target`: the logarithm for a positive quantity such as 1/Z or 1/R, whose error
measure is relative). The loss is the mean absolute difference to it over every step of every training episode
(Adam, ``--learning-rate``, mini-batches of ``--batch-size`` whole episodes, gradients clipped at norm 1). A
fraction ``--val-fraction`` of the episodes (drawn with ``--seed``) is held out; after each epoch the learning curve
records the training loss, the validation loss and the validation episodes' error under the environment's own error
measure (``loss_fn.errors``, the measure of ``info["estimation_error"]``).

**The run folder** (``--out``, or ``<runs-dir>/<env>_estimator_<seed>_<timestamp>``): ``args.yml``,
``config.yml`` (the resolved configuration), ``command.txt``, ``data.npz`` (the recorded episodes) and ``data.yml``
(what they are), ``normalisation.yml``, ``checkpoints/epoch_<k>.pt`` (network, optimiser, learning curve),
``learning_curve.csv``, ``tb/`` (TensorBoard) and ``model.pt``. The folder is locked while the run writes
(:mod:`agents.runlock`). ``--resume`` continues the run of ``--out`` from its last checkpoint (recording the data
again only if it was interrupted before ``data.npz`` was written) to its ``--epochs``: the epoch's shuffling is
drawn from ``(seed, epoch)``, so a resumed run ends with the weights an uninterrupted one ends with, bit for bit on
one machine (one torch thread, CPU). Every argument is checked before anything is written.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import math
import os
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.config import add_dataclass_arguments, run_command
from agents.envs import check_env_kwargs, env_slug, make_env
from agents.runlock import LOCK_FILE, check_unlocked, folder_lock
from vsenvs._checks import check_int, check_nonnegative, check_positive
from vsenvs.registry import ENVS, env_spec

__all__ = ["FitArgs", "FitConfig", "FitResult", "plan_fit", "fit_estimator", "record_episodes", "parse_motions",
           "far_prediction", "build_parser", "main", "CURVE_FILE", "DATA_FILE"]

#: the recorded episodes (``obs (E, T, D)``, ``target (E, T, P)`` float32 padded with zeros, ``length (E,)``,
#: ``seed (E,)``, ``motion (E,)`` index into the data spec's motions).
DATA_FILE = "data.npz"
#: one line per epoch: epoch, train_loss, val_loss, val_error_median, val_error_mean, seconds.
CURVE_FILE = "learning_curve.csv"
_CURVE_COLUMNS = ("epoch", "train_loss", "val_loss", "val_error_median", "val_error_mean", "seconds")


@dataclass
class FitArgs:
    """Arguments of ``vsenvs fit-estimator`` (each becomes a ``--kebab-case`` option; the docstrings are the help)."""

    env: str = "vsenvs/PointDepth-v0"
    """Environment id with an estimated quantity (the ids of docs/learned-perception.md)."""
    episodes: int = 300
    """Training episodes to record (the validation episodes among them)."""
    motions: str = "active-sfm,constant-velocity,random"
    """The motions of the recorded episodes, baseline specs separated by ',' (or ';'), taken in turn; 'active' is
    the environment's first default law."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Environment arguments as key=value pairs (robot=free pixel_noise=0.5); estimator=agent is implied."""
    epochs: int = 40
    """Training epochs (passes over the training episodes)."""
    hidden: int = 64
    """Hidden size of the GRU."""
    layers: int = 1
    """Number of GRU layers."""
    batch_size: int = 16
    """Episodes per mini-batch."""
    learning_rate: float = 3e-3
    """Adam's learning rate."""
    val_fraction: float = 0.1
    """Fraction of the episodes held out for the validation curve (0: none)."""
    seed: int = 0
    """Seed of the network's initialisation, the validation split and the shuffling."""
    data_seed: int = 100_000
    """Episode i of the recording resets with seed data_seed + i."""
    out: str | None = None
    """Run folder (none: <runs-dir>/<env>_estimator_<seed>_<timestamp>)."""
    runs_dir: str = "runs"
    """Parent folder of the automatically named run folders."""
    resume: bool = False
    """Continue the run of --out from its last checkpoint to --epochs (the other arguments must be the run's)."""
    torch_threads: int = 1
    """torch.set_num_threads while training (1: bit-reproducible, and fastest for a small GRU on 2 cores)."""
    progress_bar: bool = True
    """Show progress bars (tqdm)."""
    tensorboard: bool = True
    """Log the learning curve to TensorBoard in <run>/tb."""


#: the arguments that may differ between a run and its resumption.
_RESUMABLE = ("epochs", "out", "runs_dir", "resume", "torch_threads", "progress_bar", "tensorboard")


@dataclass
class FitConfig:
    """The resolved configuration of a fit (config.yml)."""

    env: str
    env_kwargs: dict[str, Any]
    motions: list[str]
    episodes: int
    epochs: int
    hidden: int
    layers: int
    batch_size: int
    learning_rate: float
    val_fraction: float
    seed: int
    data_seed: int


@dataclass
class FitResult:
    """What :func:`fit_estimator` returns."""

    run_dir: Path
    config: FitConfig
    curve: list[dict[str, float]]
    model_path: Path


@dataclass
class _Plan:
    args: FitArgs
    config: FitConfig
    run_dir: Path
    resume: bool
    command: str


def parse_motions(text: str, env_id: str) -> list[str]:
    """The motion specs of ``--motions`` (``active`` replaced by the environment's first default law).

    Raises:
        ValueError: an empty list or an unknown baseline name (listing :data:`baselines.BASELINES`).
    """
    import baselines
    from agents.policies import split_policy_list

    if not isinstance(text, str):
        raise ValueError(f"motions must be baseline specs separated by ',', got {text!r}")
    specs = [env_spec(env_id).baselines[0] if s == "active" else s for s in split_policy_list(text)]
    if not specs:
        raise ValueError(f"motions must name at least one baseline, got {text!r}")
    for spec in specs:
        name = baselines.parse_spec(spec)[0]
        if name not in baselines.BASELINES or name == "learned-estimator":
            raise ValueError(f"motions: unknown motion {spec!r}; a motion is an analytic baseline "
                             f"({', '.join(b for b in baselines.BASELINES if b != 'learned-estimator')}) or "
                             "'active' (the environment's first default law)")
    return specs


def _check_env(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    spec = env_spec(env_id)
    if not spec.predicts:
        names = ", ".join(s.id for s in ENVS if s.predicts and s.version == spec.version)
        raise ValueError(f"env: {env_id} has no estimated quantity to fit an estimator to; the environments with "
                         f"one are: {names}")
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be key=value pairs, got {env_kwargs!r}")
    kwargs = check_env_kwargs(env_id, env_kwargs)
    if kwargs.get("estimator", "agent") != "agent":
        raise ValueError(f"env_kwargs: estimator must be 'agent' (implied) for fit-estimator, got "
                         f"{kwargs['estimator']!r}")
    if kwargs.get("obs_mode", "features") != "features":
        raise ValueError(f"env_kwargs: obs_mode must be 'features' (the estimator reads the measured features), got "
                         f"{kwargs['obs_mode']!r}")
    kwargs["estimator"] = "agent"
    return kwargs


def _resolve(args: FitArgs) -> FitConfig:
    env_id = env_spec(args.env).id if isinstance(args.env, str) else None
    if env_id is None:
        raise ValueError(f"env must be an environment id, got {args.env!r}")
    env_kwargs = _check_env(env_id, args.env_kwargs)
    motions = parse_motions(args.motions, env_id)
    episodes = check_int("episodes", args.episodes, minimum=1)
    for name in ("epochs", "hidden", "layers", "batch_size", "torch_threads"):
        check_int(name, getattr(args, name), minimum=1)
    check_int("seed", args.seed, minimum=0)
    check_int("data_seed", args.data_seed, minimum=0)
    learning_rate = check_positive("learning_rate", args.learning_rate)
    val_fraction = check_nonnegative("val_fraction", args.val_fraction)
    if val_fraction >= 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {args.val_fraction!r}")
    n_val = _n_validation(episodes, val_fraction)
    if episodes - n_val < 1:
        raise ValueError(f"episodes must leave at least one training episode beside the {n_val} of val_fraction "
                         f"{val_fraction}, got {episodes}")
    return FitConfig(env=env_id, env_kwargs=env_kwargs, motions=motions, episodes=episodes, epochs=args.epochs,
                     hidden=args.hidden, layers=args.layers, batch_size=args.batch_size, learning_rate=learning_rate,
                     val_fraction=val_fraction, seed=args.seed, data_seed=args.data_seed)


def _n_validation(episodes: int, fraction: float) -> int:
    return int(math.ceil(episodes * fraction)) if fraction > 0 else 0


def _check_motions_apply(config: FitConfig) -> None:
    """Each motion made on one environment of the run (a law that does not support it, or a bad argument,
    raises here)."""
    import baselines

    env = make_env(config.env, config.env_kwargs)
    try:
        for spec in config.motions:
            try:
                baselines.make_baseline(spec, env)
            except ValueError as exc:
                raise ValueError(f"motions: {spec!r}: {exc}") from exc
    finally:
        env.close()


def plan_fit(args: FitArgs, command: str | None = None) -> _Plan:
    """Resolve and check a fit (nothing is written): the arguments, one environment and each motion made with them,
    and the run folder (not in use; empty unless ``resume``; with ``resume``, a run of the same configuration).

    Raises:
        ValueError: the first problem, naming the argument.
    """
    if not isinstance(args.resume, bool):
        raise ValueError(f"resume must be true or false, got {args.resume!r}")
    if args.resume:
        if args.out is None:
            raise ValueError("resume needs --out, the run folder to continue")
        saved = Path(args.out) / "args.yml"
        if not saved.is_file():
            raise ValueError(f"resume: {str(args.out)!r} holds no fit-estimator run (no args.yml)")
        previous = yaml.safe_load(saved.read_text(encoding="utf-8")) or {}
        differ = sorted(k for k, v in _args_data(args).items() if k not in _RESUMABLE and previous.get(k) != v)
        if differ:
            raise ValueError(f"resume: the run in {str(args.out)!r} was made with other arguments "
                             f"({', '.join(f'{k}={previous.get(k)!r}' for k in differ)}); give the run's own, or "
                             "choose another --out")
    config = _resolve(args)
    _check_motions_apply(config)
    if args.out is not None:
        run_dir = Path(args.out)
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        run_dir = Path(args.runs_dir) / f"{env_slug(config.env)}_estimator_{config.seed}_{stamp}"
    check_unlocked(run_dir)
    if not args.resume and run_dir.exists() and any(p.name != LOCK_FILE for p in run_dir.iterdir()):
        raise ValueError(f"out folder {str(run_dir)!r} exists and is not empty; use --resume to continue it, or "
                         "choose another --out")
    cmd = command if command is not None else shlex.join(["vsenvs", "fit-estimator", *sys.argv[1:]])
    return _Plan(args=args, config=config, run_dir=run_dir, resume=bool(args.resume), command=cmd)


def _args_data(args: FitArgs) -> dict[str, Any]:
    return yaml.safe_load(yaml.safe_dump(dataclasses.asdict(args)))


# ---------------------------------------------------------------------------------------------------- recording
def far_prediction(target: np.ndarray, space: Any) -> np.ndarray:
    """The bound of the Box ``space`` farthest from ``target``, per entry (P,): a prediction whose error keeps the
    success rule from ever holding (module docstring)."""
    t = np.asarray(target, dtype=np.float64)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    return np.where(t - low > high - t, low, high)


def record_episodes(env_id: str, env_kwargs: dict[str, Any], motions: Sequence[str], episodes: int, data_seed: int,
                    progress: bool = False) -> dict[str, np.ndarray]:
    """Record the training episodes (module docstring): arrays of :data:`DATA_FILE`."""
    import baselines
    from baselines.learned import motion_part

    env = make_env(env_id, env_kwargs)
    pred_space = env.unwrapped.prediction_space
    laws = [baselines.make_baseline(spec, env) for spec in motions]
    obs_all, tgt_all, lengths = [], [], []
    bar = _bar(progress, episodes, "recording", "ep")
    try:
        for i in range(episodes):
            law = laws[i % len(laws)]
            seed = data_seed + i
            obs, info = env.reset(seed=seed)
            law.reset(seed=seed)
            o_ep, t_ep = [], []
            while True:
                o_ep.append(np.asarray(obs, dtype=np.float32))
                motion = motion_part(law.predict(obs, info=info)[0], env)
                # the step's target is known after the step; the far bound from the last one known is as far
                action = env.flatten(motion, far_prediction(info["prediction"]["target"], pred_space))
                obs, _, terminated, truncated, info = env.step(action)
                t_ep.append(np.asarray(info["prediction"]["target"], dtype=np.float32))
                if terminated or truncated:
                    break
            obs_all.append(np.stack(o_ep))
            tgt_all.append(np.stack(t_ep))
            lengths.append(len(o_ep))
            if bar is not None:
                bar.update(1)
    finally:
        env.close()
        if bar is not None:
            bar.close()
    T = max(lengths)
    D, P = obs_all[0].shape[1], tgt_all[0].shape[1]
    obs_arr = np.zeros((episodes, T, D), dtype=np.float32)
    tgt_arr = np.zeros((episodes, T, P), dtype=np.float32)
    for i, (o, t) in enumerate(zip(obs_all, tgt_all)):
        obs_arr[i, :len(o)] = o
        tgt_arr[i, :len(t)] = t
    return {"obs": obs_arr, "target": tgt_arr, "length": np.asarray(lengths, dtype=np.int64),
            "seed": data_seed + np.arange(episodes, dtype=np.int64),
            "motion": np.arange(episodes, dtype=np.int64) % len(motions)}


def _bar(progress: bool, total: int, desc: str, unit: str) -> Any:
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)


# ---------------------------------------------------------------------------------------------------- training
def _inputs(obs: np.ndarray) -> np.ndarray:
    """:func:`baselines.learned.step_input` of every step of padded episodes (E, T, D) -> (E, T, 2 D)."""
    prev = np.concatenate([obs[:, :1], obs[:, :-1]], axis=1)
    return np.concatenate([obs, obs - prev], axis=2).astype(np.float64)


def _normalisation(x: np.ndarray, y: np.ndarray, mask: np.ndarray, low: np.ndarray) -> dict[str, Any]:
    """Means and standard deviations of the inputs and of the transformed targets over the masked steps."""
    transform = "log" if bool(np.all(low >= 0.0)) else "identity"
    xs = x[mask]
    ys = y[mask].astype(np.float64)
    if transform == "log":
        ys = np.log(np.maximum(ys, 1e-9))
    x_std = xs.std(axis=0)
    y_std = ys.std(axis=0)
    return {"transform": transform,
            "input_mean": xs.mean(axis=0).tolist(), "input_std": np.where(x_std > 1e-8, x_std, 1.0).tolist(),
            "target_mean": ys.mean(axis=0).tolist(), "target_std": np.where(y_std > 1e-8, y_std, 1.0).tolist()}


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def _yaml_bytes(data: Any) -> bytes:
    return yaml.safe_dump(data, sort_keys=False).encode("utf-8")


def _torch_bytes(obj: Any) -> bytes:
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _load_checkpoint(run_dir: Path) -> dict[str, Any] | None:
    """The last checkpoint of the run that can be read, or None."""
    import torch

    paths = sorted((run_dir / "checkpoints").glob("epoch_*.pt"))
    for path in reversed(paths):
        try:
            return torch.load(path, map_location="cpu", weights_only=False)
        except Exception:  # noqa: BLE001,S112 - a truncated checkpoint: try the one before
            continue
    return None


def _load_data(run_dir: Path) -> dict[str, np.ndarray] | None:
    path = run_dir / DATA_FILE
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{str(path)!r} cannot be read ({type(exc).__name__}: {exc}); remove it to record the "
                         "data again") from exc


def _data_spec(config: FitConfig, data: dict[str, np.ndarray], env: Any) -> dict[str, Any]:
    unwrapped = env.unwrapped
    return {
        "env": config.env,
        "env_kwargs": config.env_kwargs,
        "motions": config.motions,
        "episodes": int(data["length"].shape[0]),
        "episodes_per_motion": {m: int(np.sum(data["motion"] == i)) for i, m in enumerate(config.motions)},
        "seeds": [int(data["seed"][0]), int(data["seed"][-1])],
        "steps": int(data["length"].sum()),
        "dt": float(unwrapped.dt),
        "observation_size": int(data["obs"].shape[2]),
        "prediction_size": int(data["target"].shape[2]),
        "input": "step k: [o_k, o_k - o_{k-1}] (o_{-1} = o_0), o_k the agent-mode observation the prediction of "
                 "step k is made from (baselines.learned.step_input)",
        "target": "info['prediction']['target'] of step k: the true value at the start of step k",
        "prediction_low": unwrapped.prediction_space.low.tolist(),
        "prediction_high": unwrapped.prediction_space.high.tolist(),
    }


def fit_estimator(args: FitArgs, command: str | None = None) -> FitResult:
    """Plan (every check), record the data (or read it back on resume), train to ``args.epochs`` with a checkpoint
    after each epoch, write the model (module docstring).

    Raises:
        ValueError: a bad argument, before anything is written; a run folder in use by another run.
    """
    plan = plan_fit(args, command=command)
    import torch

    with folder_lock(plan.run_dir):
        if not plan.resume and any(p.name != LOCK_FILE for p in plan.run_dir.iterdir()):
            raise ValueError(f"out folder {str(plan.run_dir)!r} was filled by another run meanwhile; choose "
                             "another --out")
        threads = torch.get_num_threads()
        torch.set_num_threads(int(args.torch_threads))
        try:
            return _run(plan)
        finally:
            torch.set_num_threads(threads)


def _run(plan: _Plan) -> FitResult:
    import torch

    from baselines.estimator_net import EstimatorNet
    from baselines.learned import DATA_SPEC_FILE, MODEL_FILE, NORMALISATION_FILE

    config, run_dir, args = plan.config, plan.run_dir, plan.args
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    _write_atomic(run_dir / "args.yml", _yaml_bytes(_args_data(args)))
    _write_atomic(run_dir / "config.yml", _yaml_bytes(dataclasses.asdict(config)))
    with open(run_dir / "command.txt", "a" if plan.resume else "w", encoding="utf-8") as fh:
        fh.write(plan.command + "\n")
    data = _load_data(run_dir) if plan.resume else None
    if data is None:
        data = record_episodes(config.env, config.env_kwargs, config.motions, config.episodes, config.data_seed,
                               progress=bool(args.progress_bar))
        buf = io.BytesIO()
        np.savez_compressed(buf, **data)
        _write_atomic(run_dir / DATA_FILE, buf.getvalue())
    env = make_env(config.env, config.env_kwargs)
    try:
        _write_atomic(run_dir / DATA_SPEC_FILE, _yaml_bytes(_data_spec(config, data, env)))
        loss_fn = env.unwrapped.loss_fn
        low = env.unwrapped.prediction_space.low.astype(np.float64)
        E, T = data["length"].shape[0], data["obs"].shape[1]
        mask = np.arange(T)[None, :] < data["length"][:, None]
        split = np.random.default_rng(config.seed).permutation(E)
        n_val = _n_validation(E, config.val_fraction)
        val_idx, train_idx = np.sort(split[:n_val]), np.sort(split[n_val:])
        x = _inputs(data["obs"])
        norm = _normalisation(x[train_idx], data["target"][train_idx], mask[train_idx], low)
        _write_atomic(run_dir / NORMALISATION_FILE, _yaml_bytes(norm))
        from baselines.learned import encode_target

        xn = ((x - np.asarray(norm["input_mean"])) / np.asarray(norm["input_std"])).astype(np.float32)
        yn = encode_target(np.where(mask[..., None], data["target"], 1.0), norm).astype(np.float32)
        X, Y, M = torch.from_numpy(xn), torch.from_numpy(yn), torch.from_numpy(mask.astype(np.float32))

        torch.manual_seed(config.seed)
        architecture = {"input_size": int(x.shape[2]), "output_size": int(Y.shape[2]), "hidden": config.hidden,
                        "layers": config.layers}
        net = EstimatorNet(**architecture)
        opt = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
        curve: list[dict[str, float]] = []
        start = 0
        if plan.resume:
            ckpt = _load_checkpoint(run_dir)
            if ckpt is not None:
                net.load_state_dict(ckpt["state_dict"])
                opt.load_state_dict(ckpt["optimizer"])
                curve, start = list(ckpt["curve"]), int(ckpt["epoch"])
        writer = None
        if args.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(run_dir / "tb"), purge_step=start + 1)
        bar = _bar(bool(args.progress_bar), max(config.epochs - start, 0), "epochs", "epoch")
        began = time.time() - (curve[-1]["seconds"] if curve else 0.0)
        try:
            for epoch in range(start + 1, config.epochs + 1):
                train_loss = _epoch(net, opt, X, Y, M, train_idx, config, epoch)
                row = {"epoch": epoch, "train_loss": train_loss,
                       **_validate(net, X, Y, M, val_idx, data, norm, loss_fn), "seconds": time.time() - began}
                curve.append(row)
                _write_atomic(run_dir / "checkpoints" / f"epoch_{epoch:04d}.pt", _torch_bytes(
                    {"state_dict": net.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch, "curve": curve}))
                _write_curve(run_dir / CURVE_FILE, curve)
                if writer is not None:
                    for key in ("train_loss", "val_loss", "val_error_median", "val_error_mean"):
                        if math.isfinite(row[key]):
                            writer.add_scalar(f"estimator/{key}", row[key], epoch)
                    writer.flush()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{train_loss:.4f}", val_error=f"{row['val_error_median']:.4f}")
        finally:
            if bar is not None:
                bar.close()
            if writer is not None:
                writer.close()
        _write_curve(run_dir / CURVE_FILE, curve)
        model_path = run_dir / MODEL_FILE
        _write_atomic(model_path, _torch_bytes({"state_dict": net.state_dict(), "architecture": architecture}))
    finally:
        env.close()
    return FitResult(run_dir=run_dir, config=config, curve=curve, model_path=model_path)


def _masked_l1(net: Any, X: Any, Y: Any, M: Any) -> Any:
    out, _ = net(X)
    err = (out - Y).abs().mean(dim=2)
    return (err * M).sum() / M.sum()


def _epoch(net: Any, opt: Any, X: Any, Y: Any, M: Any, train_idx: np.ndarray, config: FitConfig,
           epoch: int) -> float:
    """One pass over the training episodes in mini-batches, shuffled by ``(seed, epoch)``; the mean loss."""
    import torch

    net.train()
    order = train_idx[np.random.default_rng([config.seed, epoch]).permutation(len(train_idx))]
    total, weight = 0.0, 0.0
    for b in range(0, len(order), config.batch_size):
        idx = torch.from_numpy(order[b:b + config.batch_size])
        loss = _masked_l1(net, X[idx], Y[idx], M[idx])
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        n = float(M[idx].sum())
        total += float(loss.detach()) * n
        weight += n
    return total / weight


def _validate(net: Any, X: Any, Y: Any, M: Any, val_idx: np.ndarray, data: dict[str, np.ndarray],
              norm: dict[str, Any], loss_fn: Any) -> dict[str, float]:
    """The validation loss and the environment's error measure over every step of the validation episodes."""
    import torch

    from baselines.learned import decode_target

    if len(val_idx) == 0:
        return {"val_loss": math.nan, "val_error_median": math.nan, "val_error_mean": math.nan}
    net.eval()
    idx = torch.from_numpy(val_idx)
    with torch.no_grad():
        loss = float(_masked_l1(net, X[idx], Y[idx], M[idx]))
        out, _ = net(X[idx])
    pred = decode_target(out.numpy().astype(np.float64), norm)
    mask = M[idx].numpy() > 0
    errors = loss_fn.errors(pred[mask], data["target"][val_idx][mask], (int(mask.sum()),))
    return {"val_loss": loss, "val_error_median": float(np.median(errors)), "val_error_mean": float(np.mean(errors))}


def _write_curve(path: Path, curve: list[dict[str, float]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(_CURVE_COLUMNS)
    for row in curve:
        w.writerow([row["epoch"], *(f"{row[k]:.6g}" for k in _CURVE_COLUMNS[1:])])
    _write_atomic(path, buf.getvalue().encode("utf-8"))


# ---------------------------------------------------------------------------------------------------- command line
def build_parser(prog: str = "vsenvs fit-estimator") -> argparse.ArgumentParser:
    """The argument parser generated from :class:`FitArgs`."""
    from agents.cli import _plain_text

    summary = " ".join((__doc__ or "").split("\n\n")[0].split())
    parser = argparse.ArgumentParser(prog=prog, description=_plain_text(summary))
    add_dataclass_arguments(parser, FitArgs)
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "vsenvs fit-estimator") -> int:
    """Entry point of ``vsenvs fit-estimator``; invalid arguments exit with status 2 and a message."""
    done = run_command(FitArgs, build_parser(prog), fit_estimator, prog, argv)
    if done is None:
        return 130
    _, result, started = done
    last = result.curve[-1] if result.curve else {}
    print(f"run folder: {result.run_dir}")
    print(f"model: {result.model_path} ({len(result.curve)} epochs; last train loss {last.get('train_loss', 'n/a')}, "
          f"validation error median {last.get('val_error_median', 'n/a')})")
    print(f"wall time: {time.time() - started:.0f} s")
    return 0
