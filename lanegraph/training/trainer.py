"""The training loop behind ``lanegraph train``: linear, resumable exactly, logged as JSON Lines.

Batches are drawn in a seeded, scene-grouped order (epoch e uses the permutation of (seed, e)),
counted by samples consumed, so a resumed run sees exactly the batches an uninterrupted one would.
Checkpoints: ``last`` every ``checkpoint_every`` steps holds the model, the optimizer state, the step and
the torch RNG state; ``best`` (by validation M-F) and ``validated-STEP`` (the last two validations) hold
the model alone. Their ``best_M-F`` is null until a validation has run (the progress bar and ``lanegraph train``'s last line show no score before one either).

Under ``torchrun`` (``WORLD_SIZE`` > 1) the model is wrapped in DistributedDataParallel (NCCL on
GPUs, gloo on CPUs); each of the W processes takes its ``batch_size`` share of a global batch of
W × batch_size samples, and every loss term is normalised by its count over the whole global batch,
so W processes make the update one process makes on the combined batch (exactly, when the
normalisation layers do not use batch statistics: ``model.norm=group``). Process 0 validates, logs
and writes checkpoints. ``optim.amp`` trains in mixed precision where the device has it natively
(see :func:`mixed_precision_dtype`); losses are always computed in float32.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Iterator

import torch

from lanegraph.config import TrainConfig, config_from_dict, config_to_dict
from lanegraph.data.batch import Batch, collate_samples
from lanegraph.data.dataset import (
    FrameSampling,
    LaneGraphDataset,
    SceneGroupedSampler,
    cached_sequences,
    open_sequences,
)
from lanegraph.errors import InputError
from lanegraph.inference.predict import predict_dataset
from lanegraph.metrics.stsu import STSUMetrics
from lanegraph.models.build import build_model
from lanegraph.models.checkpoint import VALIDATED, read_checkpoint, remove_checkpoint, save_checkpoint, validated_checkpoints
from lanegraph.training.losses import build_loss, weighted_total
from lanegraph.training.run_lock import RunLock


def _optimizer_tensors(opt: torch.optim.Optimizer) -> dict[str, torch.Tensor]:
    out = {}
    for i, state in opt.state_dict()["state"].items():
        for k, v in state.items():
            out[f"opt/{i}/{k}"] = v if isinstance(v, torch.Tensor) else torch.tensor(v)
    return out


def _restore_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor]) -> None:
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith("extra/opt/"):
            _, _, i, k = key.split("/", 3)
            state.setdefault(int(i), {})[k] = v
    sd = opt.state_dict()
    sd["state"] = state
    opt.load_state_dict(sd)


def _init_distributed() -> tuple[int, int, int]:
    """(world size, rank, local rank) from torchrun's environment; initialises the process group once."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 1, 0, 0
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return world, dist.get_rank(), int(os.environ.get("LOCAL_RANK", "0"))


def build_train_set(cfg: TrainConfig) -> LaneGraphDataset:
    """The training samples of ``cfg.data`` (``data.train``'s train split, its frame sampling, ``cfg.seed``)."""
    d = cfg.data
    return LaneGraphDataset(open_sequences(d.train, "train", d.train_limit),
                            FrameSampling(d.past, d.future, window_s=d.window_s, random_frames=d.random_frames),
                            seed=cfg.seed)


def build_train_sampler(cfg: TrainConfig, train_set: LaneGraphDataset) -> SceneGroupedSampler:
    """The order a training of ``cfg`` visits ``train_set`` in (``data.scenes_at_once``, ``data.samples_per_scene``)."""
    d = cfg.data
    return SceneGroupedSampler(train_set, cfg.seed, d.scenes_at_once, d.samples_per_scene)


def mixed_precision_dtype(device: torch.device) -> torch.dtype | None:
    """The autocast dtype for ``device``: bfloat16 on GPUs that have it (float16, with loss scaling,
    on older ones) and on CPUs with native bfloat16 (AVX512-BF16 / AMX, about 1.6× faster here);
    None (float32) on other CPUs, where bfloat16 would be emulated and slower."""
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    if device.type == "cpu":
        try:
            return torch.bfloat16 if torch.ops.mkldnn._is_mkldnn_bf16_supported() else None
        except (AttributeError, RuntimeError):
            return None
    return None


class Trainer:
    """One training into one run folder ``out_dir``, which it holds locked (:mod:`lanegraph.training.run_lock`)
    from its creation to the end of :meth:`run`, so that a second training into that folder is refused at once."""

    def __init__(self, cfg: TrainConfig, out_dir: str | Path, device: str | None = None) -> None:
        self.cfg, self.out = cfg, Path(out_dir)
        self.world, self.rank, local_rank = _init_distributed()
        # Process 0 is the only writer into the folder, so it alone holds the lock.
        self._lock = RunLock(self.out) if self.rank == 0 else None
        self._hold_lock()
        try:
            self._setup(device, local_rank)
        except BaseException:
            self.release_lock()
            raise

    def _hold_lock(self) -> None:
        if self._lock is not None:
            self._lock.acquire()

    def release_lock(self) -> None:
        """Let another training write into the run folder (:meth:`run` does this when it ends)."""
        if self._lock is not None:
            self._lock.release()

    def _setup(self, device: str | None, local_rank: int) -> None:
        cfg = self.cfg
        if device is None:
            device = f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        if cfg.deterministic:
            # oneDNN picks convolution algorithms by batch size: the same sample then gives slightly
            # different numbers in a batch of 1 and of 2 (enough to flip near-tied Hungarian matches).
            torch.backends.mkldnn.enabled = False
            torch.use_deterministic_algorithms(True, warn_only=True)
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.manual_seed(cfg.seed)
        d = cfg.data
        self.train_set = build_train_set(cfg)
        val_sequences = open_sequences(d.val, "val", d.val_limit)
        if d.val_in_memory:
            val_sequences = cached_sequences(val_sequences, max_frames=None)
        self.val_set = LaneGraphDataset(val_sequences,
                                        FrameSampling(d.past, d.future, spacing_s=d.eval_spacing_s), seed=cfg.seed,
                                        frames_per_sequence=d.val_frames_per_sequence)
        if not len(self.train_set):
            raise InputError(f"data.train: {d.train} has no labelled frames")
        if not len(self.val_set):  # every validation would score nothing: M-F 0, and "best" never chosen
            raise InputError(f"data.val: {d.val} has no labelled frames in its val split "
                             f"({len(self.val_set.sequences)} sequence(s)); give data.val a dataset with a val split")
        self.model = build_model(cfg.model).to(self.device)
        if cfg.optim.init_from:
            self._init_from(cfg.optim.init_from)
        self.net: torch.nn.Module = self.model  # what the training step calls (the DDP wrapper when distributed)
        if self.world > 1:
            from torch.nn.parallel import DistributedDataParallel

            if self.device.type == "cuda":
                self.model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(self.model)
            # Not every output feeds every loss (the centerline head without its loss): let DDP skip them.
            self.net = DistributedDataParallel(self.model, device_ids=[self.device.index] if self.device.type == "cuda"
                                               else None, find_unused_parameters=True)
            torch.manual_seed(cfg.seed + 1000 * self.rank)  # different dropout per process
        o = cfg.optim
        if o.schedule not in ("constant", "cosine"):
            raise InputError(f"optim.schedule: expected constant or cosine, got {o.schedule!r}")
        trained = [(n, p) for n, p in self.model.named_parameters() if p.requires_grad]  # not a frozen stem
        backbone = [p for n, p in trained if n.startswith("encoder.backbone.")]
        ids = {id(p) for p in backbone}
        rest = [p for _, p in trained if id(p) not in ids]
        groups = [{"params": rest, "lr_scale": 1.0}] + ([{"params": backbone, "lr_scale": o.backbone_lr_scale}] if backbone else [])
        self.opt = torch.optim.AdamW(groups, lr=o.lr, weight_decay=o.weight_decay)
        self.amp_dtype = mixed_precision_dtype(self.device) if o.amp and not cfg.deterministic else None
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp_dtype == torch.float16 and self.device.type == "cuda")
        self.criterion = build_loss(o)
        self.step = 0
        self.best: float | None = None  # the best validation M-F; None until a validation has run
        # Seconds spent in run() up to self.step, carried through "last" so the log's time_s keeps counting
        # across resumed runs instead of restarting at 0 with each one.
        self.elapsed_s = 0.0
        self._run_started: float | None = None
        self._orders: dict[int, list[int]] = {}
        self._epoch_length: int | None = None

    # ----------------------------------------------------------------- data
    def _sampler(self) -> SceneGroupedSampler:
        return build_train_sampler(self.cfg, self.train_set)

    def _order(self, epoch: int) -> list[int]:
        if epoch not in self._orders:
            sampler = self._sampler()
            sampler.set_epoch(epoch)
            self._orders = {epoch: list(sampler)}
        return self._orders[epoch]

    def epoch_length(self) -> int:
        """Samples in one pass of the training order (all samples, or samples_per_scene of each scene)."""
        if self._epoch_length is None:
            self._epoch_length = len(self._sampler())
        return self._epoch_length

    def _batch(self, step: int) -> Batch:
        """This process's share of the global batch of ``step`` (samples counted over all processes)."""
        b, n = self.cfg.optim.batch_size, self.epoch_length()  # an epoch is one pass of the order
        first = (step * self.world + self.rank) * b
        items = []
        for c in range(first, first + b):
            epoch, pos = divmod(c, n)
            self.train_set.set_epoch(epoch)
            items.append(self.train_set[self._order(epoch)[pos]])
        return collate_samples(items)

    def batches(self, start: int, end: int) -> Iterator[Batch]:
        """The batches of steps ``start`` … ``end`` − 1 in order. With ``data.prefetch`` the next one is made
        in a background thread while the caller trains on the current one: rendering and label fitting are
        mostly OpenCV and NumPy, which let go of the interpreter, so they overlap the step. The batches are
        the same either way — each sample depends only on (seed, epoch, index), and only that thread makes them."""
        if not self.cfg.data.prefetch:
            for step in range(start, end):
                yield self._batch(step)
            return
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="lanegraph-batch") as pool:
            upcoming = pool.submit(self._batch, start) if start < end else None
            for step in range(start, end):
                batch = upcoming.result()
                upcoming = pool.submit(self._batch, step + 1) if step + 1 < end else None
                try:
                    yield batch
                except GeneratorExit:  # the caller stopped early: let the batch in the making finish, drop it
                    if upcoming is not None:
                        upcoming.cancel()
                    raise

    # ---------------------------------------------------------------- steps
    def learning_rate(self, step: int) -> float:
        """The base learning rate at ``step`` (0-based): linear warm-up, then constant or cosine decay."""
        o = self.cfg.optim
        if step < o.warmup_steps:
            return o.lr * (0.01 + 0.99 * step / o.warmup_steps)
        if o.schedule == "cosine":
            span = max(1, o.steps - o.warmup_steps)
            progress = min(1.0, (step - o.warmup_steps) / span)
            return o.lr * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * progress)))
        return o.lr

    def _normalised_terms(self, sums_and_counts: dict) -> dict:
        """(sum, count) per term → sum / count over the global batch, scaled by W because DDP averages gradients."""
        names = list(sums_and_counts)
        counts = torch.stack([sums_and_counts[k][1].detach().float() for k in names])
        if self.world > 1:
            import torch.distributed as dist

            dist.all_reduce(counts)
        return {k: (sums_and_counts[k][0] * self.world / counts[i] if counts[i] > 0 else sums_and_counts[k][0])
                for i, k in enumerate(names)}

    def train_step(self, batch: Batch) -> dict:
        self.net.train()
        lr = self.learning_rate(self.step)
        for group in self.opt.param_groups:
            group["lr"] = lr * group["lr_scale"]
        batch = batch.to(self.device)
        with torch.autocast(self.device.type, dtype=self.amp_dtype or torch.float32, enabled=self.amp_dtype is not None):
            out = self.net(batch.images, batch.K, batch.cam_from_ref_ground, batch.frame_mask, ref=batch.ref)
        layers = [out] + (out["aux"] if self.cfg.optim.aux_loss else [])
        terms = [self._normalised_terms(self.criterion.sums_and_counts(o, batch.control_points, batch.adjacency))
                 for o in layers]
        loss = sum(weighted_total(t, self.cfg.optim.loss_weights) for t in terms)
        extra = {}
        if self.cfg.optim.centerline_loss_weight > 0 and "centerline_logits" in out:
            from lanegraph.training.losses import centerline_loss

            # A mean over the same number of cells per sample: equal shares average exactly across processes.
            bev = centerline_loss(out["centerline_logits"].float(), batch.centerlines, self.model.fov_grid)
            loss = loss + self.cfg.optim.centerline_loss_weight * bev
            extra["centerline"] = bev.detach()
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(self.opt)
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.optim.grad_clip)
        self.scaler.step(self.opt)
        self.scaler.update()
        logged = {"loss": loss.detach(), **{k: v.detach() for k, v in terms[0].items()}, **extra}
        values = torch.stack([v.float() for v in logged.values()])
        if self.world > 1:  # log the global batch's values, not process 0's share
            import torch.distributed as dist

            dist.all_reduce(values)
            values /= self.world
        return {"loss": float(values[0]), "lr": lr, **{k: float(v) for k, v in zip(list(logged)[1:], values[1:].tolist())}}

    @torch.no_grad()
    def evaluate(self) -> dict:
        self.model.eval()
        metrics = STSUMetrics()
        for pred in predict_dataset(self.model, self.val_set, device=self.device):
            metrics.update(pred.graph, pred.sample.truth())
        return metrics.compute()

    # ----------------------------------------------------------- checkpoints
    def save(self, name: str, extra_meta: dict | None = None, resumable: bool = True) -> None:
        """Write checkpoint ``name`` of the run folder; ``resumable`` adds the optimizer moments and the RNG state
        that :meth:`resume` reads (only "last" needs them: "best" is for evaluation and ``optim.init_from``, and
        without them it is a third of the size)."""
        if self.rank != 0:
            return
        tensors = {}
        if resumable:
            tensors = _optimizer_tensors(self.opt)
            tensors["rng/torch"] = torch.get_rng_state()
        save_checkpoint(self.out / name, self.model, self.cfg,
                        {"step": self.step, "best_M-F": self.best, "elapsed_s": round(self._elapsed(), 2), **(extra_meta or {})},
                        tensors)

    def _elapsed(self) -> float:
        """Seconds of training up to now: those before this run() (resumed ones included) and this run()'s."""
        running = 0.0 if self._run_started is None else time.time() - self._run_started
        return self.elapsed_s + running

    def _keep_validated(self, val: dict) -> None:
        """This validation's weights as ``validated-STEP``; of the earlier ones only the one before stays."""
        self.save(f"{VALIDATED}{self.step}", {"val": val}, resumable=False)
        for old in validated_checkpoints(self.out)[:-2]:
            remove_checkpoint(old)

    def resume(self) -> bool:
        self._hold_lock()
        last = self.out / "last.json"
        if not last.exists():
            return False
        meta, tensors = read_checkpoint(last)
        # Compare with the defaults filled in, so a key added to the config since then is no difference.
        if config_to_dict(config_from_dict(meta["config"], str(last))) != config_to_dict(self.cfg):
            raise InputError(f"{last}: saved with a different config; resume with the same config or another --out")
        self.model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model/")})
        _restore_optimizer(self.opt, tensors)
        if self.world == 1:  # other processes keep their own (seeded) dropout streams
            torch.set_rng_state(tensors["extra/rng/torch"])
        self.step = int(meta["metadata"]["step"])
        best = meta["metadata"].get("best_M-F")
        # Earlier releases saved -1.0 for "not validated yet": read as None, never shown as a score.
        self.best = None if best is None or float(best) < 0 else float(best)
        # Checkpoints of earlier releases lack it: their resumed time_s start again at 0, as they used to.
        self.elapsed_s = float(meta["metadata"].get("elapsed_s", 0.0))
        self._truncate_log()
        return True

    def _init_from(self, path: str) -> None:
        """Model weights of another checkpoint of the same architecture (``optim.init_from``)."""
        _, tensors = read_checkpoint(path)
        state = {k[6:]: v for k, v in tensors.items() if k.startswith("model/")}
        try:
            self.model.load_state_dict(state)
        except RuntimeError as e:
            raise InputError(f"optim.init_from: {path}: weights do not fit the configured model "
                             f"({str(e).splitlines()[0][:160]})") from None

    def _truncate_log(self) -> None:
        """Drop log lines of steps after the resumed checkpoint (a killed run logged them; they are redone)."""
        path = self.out / "log.jsonl"
        if self.rank != 0 or not path.exists():
            return
        from lanegraph.atomic_files import atomic_write_text

        lines = path.read_text(encoding="utf-8").splitlines()
        kept = []
        for line in lines:
            try:
                if json.loads(line).get("step", 0) <= self.step:
                    kept.append(line)
            except json.JSONDecodeError:  # a line cut off by the kill
                continue
        if len(kept) != len(lines):
            atomic_write_text(path, "".join(k + "\n" for k in kept))

    def run(self, progress: bool = True, stop_after: int | None = None) -> dict:
        """Train up to ``optim.steps`` (or ``stop_after`` more steps, saving ``last`` when stopping early);
        the run folder is unlocked when it returns or raises. Returns the step and ``best_M-F`` (None
        when no validation has run yet)."""
        self._hold_lock()  # again, when an earlier run() of this trainer let go of it
        try:
            return self._run(progress, stop_after)
        finally:
            self.release_lock()

    def _run(self, progress: bool, stop_after: int | None) -> dict:
        from tqdm import tqdm

        main = self.rank == 0
        self._truncate_log()  # a run killed before its first checkpoint restarts at 0: its lines go
        log = (self.out / "log.jsonl").open("a", encoding="utf-8") if main else None
        cfg = self.cfg
        bar = tqdm(total=cfg.optim.steps, initial=self.step, disable=not (progress and main), file=sys.stderr, desc="train")
        self._run_started = time.time()
        end = cfg.optim.steps if stop_after is None else min(cfg.optim.steps, self.step + stop_after)
        batches = self.batches(self.step, end)
        try:
            for batch in batches:
                stats = self.train_step(batch)
                self.step += 1
                bar.update(1)
                bar.set_postfix(self.progress_postfix(stats["loss"]))
                if main and (self.step % cfg.log_every == 0 or self.step == end):
                    log.write(json.dumps({"step": self.step, "time_s": round(self._elapsed(), 2), **stats}) + "\n")
                    log.flush()
                if self.step % cfg.val_every == 0 or self.step == cfg.optim.steps:
                    if main:
                        result = self.evaluate()
                        val = {k: result[k] for k in ("M-F", "Detect", "C-F")}
                        log.write(json.dumps({"step": self.step, "val": val}) + "\n")
                        log.flush()
                        if self.best is None or result["M-F"] > self.best:
                            self.best = result["M-F"]
                            self.save("best", {"val": val}, resumable=False)
                        self._keep_validated(val)
                        bar.set_postfix(self.progress_postfix(stats["loss"]))
                    self._barrier()  # the others wait for process 0's validation
                if self.step % cfg.checkpoint_every == 0 or self.step in (cfg.optim.steps, end):
                    self.save("last")
        finally:
            self.elapsed_s, self._run_started = self._elapsed(), None
            batches.close()
            bar.close()
            if log is not None:
                log.close()
        return {"step": self.step, "best_M-F": self.best}

    def progress_postfix(self, loss: float) -> dict[str, str]:
        """The progress bar's postfix: the loss, and the best validation M-F once there is one (no placeholder before)."""
        postfix = {"loss": f"{loss:.3f}"}
        if self.best is not None:
            postfix["best M-F"] = f"{self.best:.4f}"
        return postfix

    def _barrier(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()
