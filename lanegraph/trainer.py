"""The training loop behind ``lanegraph train``: linear, resumable exactly, logged as JSON Lines.

Batches are drawn in a seeded, scene-grouped order (epoch e uses the permutation of (seed, e)),
counted by samples consumed, so a resumed run sees exactly the batches an uninterrupted one would.
Checkpoints (``last`` every ``checkpoint_every`` steps, ``best`` by validation M-F) hold the model,
the optimizer state, the step and the torch RNG state.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import torch

from lanegraph.checkpoint import read_checkpoint, save_checkpoint
from lanegraph.config import TrainConfig, build_model, config_to_dict
from lanegraph.errors import InputError
from lanegraph.lane_graph import LaneGraph
from lanegraph.lane_graph_dataset import FrameSampling, LaneGraphDataset, SceneGroupedSampler, collate_samples, open_sequences
from lanegraph.lane_losses import LaneGraphLoss, weighted_total
from lanegraph.stsu_metrics import STSUMetrics
from lanegraph.temporal_bev_model import outputs_to_lane_graphs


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


class Trainer:
    def __init__(self, cfg: TrainConfig, out_dir: str | Path) -> None:
        self.cfg, self.out = cfg, Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(cfg.seed)
        d = cfg.data
        self.train_set = LaneGraphDataset(open_sequences(d.train, "train", d.train_limit),
                                          FrameSampling(d.past, d.future, window_s=d.window_s), seed=cfg.seed)
        self.val_set = LaneGraphDataset(open_sequences(d.val, "val", d.val_limit),
                                        FrameSampling(d.past, d.future, spacing_s=d.eval_spacing_s), seed=cfg.seed)
        if not len(self.train_set):
            raise InputError(f"data.train: {d.train} has no labelled frames")
        self.model = build_model(cfg.model)
        o = cfg.optim
        if o.schedule not in ("constant", "cosine"):
            raise InputError(f"optim.schedule: expected constant or cosine, got {o.schedule!r}")
        backbone = [p for n, p in self.model.named_parameters() if n.startswith("encoder.backbone.")]
        ids = {id(p) for p in backbone}
        rest = [p for p in self.model.parameters() if id(p) not in ids]
        groups = [{"params": rest, "lr_scale": 1.0}] + ([{"params": backbone, "lr_scale": o.backbone_lr_scale}] if backbone else [])
        self.opt = torch.optim.AdamW(groups, lr=o.lr, weight_decay=o.weight_decay)
        self.criterion = LaneGraphLoss()
        self.step = 0
        self.best = -1.0
        self._orders: dict[int, list[int]] = {}

    # ----------------------------------------------------------------- data
    def _order(self, epoch: int) -> list[int]:
        if epoch not in self._orders:
            sampler = SceneGroupedSampler(self.train_set, self.cfg.seed, self.cfg.data.scenes_at_once)
            sampler.set_epoch(epoch)
            self._orders = {epoch: list(sampler)}
        return self._orders[epoch]

    def _batch(self, step: int) -> dict:
        b, n = self.cfg.optim.batch_size, len(self.train_set)
        items = []
        for c in range(step * b, (step + 1) * b):
            epoch, pos = divmod(c, n)
            self.train_set.set_epoch(epoch)
            items.append(self.train_set[self._order(epoch)[pos]])
        return collate_samples(items)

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

    def train_step(self, batch: dict) -> dict:
        self.model.train()
        lr = self.learning_rate(self.step)
        for group in self.opt.param_groups:
            group["lr"] = lr * group["lr_scale"]
        out = self.model(batch["images"], batch["K"], batch["cam_from_ref_ground"], batch["frame_mask"])
        layers = [out] + (out["aux"] if self.cfg.optim.aux_loss else [])
        terms = [self.criterion(o, batch["control_points"], batch["adjacency"]) for o in layers]
        loss = sum(weighted_total(t, self.cfg.optim.loss_weights) for t in terms)
        extra = {}
        if self.cfg.optim.centerline_loss_weight > 0 and "centerline_logits" in out:
            from lanegraph.temporal_bev_model import centerline_loss

            bev = centerline_loss(out["centerline_logits"], batch["centerlines"], self.model.fov_grid)
            loss = loss + self.cfg.optim.centerline_loss_weight * bev
            extra["centerline"] = float(bev.detach())
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.optim.grad_clip)
        self.opt.step()
        return {"loss": float(loss.detach()), "lr": lr, **{k: float(v.detach()) for k, v in terms[0].items()}, **extra}

    @torch.no_grad()
    def evaluate(self) -> dict:
        self.model.eval()
        metrics = STSUMetrics()
        for i in range(len(self.val_set)):
            s = collate_samples([self.val_set[i]])
            graph = outputs_to_lane_graphs(self.model(s["images"], s["K"], s["cam_from_ref_ground"], s["frame_mask"]))[0]
            adj = s["adjacency"][0]
            metrics.update(graph, LaneGraph(s["control_points"][0].double().numpy(), edges=torch.nonzero(adj).numpy()))
        return metrics.compute()

    # ----------------------------------------------------------- checkpoints
    def save(self, name: str, extra_meta: dict | None = None) -> None:
        tensors = _optimizer_tensors(self.opt)
        tensors["rng/torch"] = torch.get_rng_state()
        save_checkpoint(self.out / name, self.model, self.cfg, {"step": self.step, "best_M-F": self.best, **(extra_meta or {})},
                        tensors)

    def resume(self) -> bool:
        last = self.out / "last.json"
        if not last.exists():
            return False
        meta, tensors = read_checkpoint(last)
        if meta["config"] != config_to_dict(self.cfg):
            raise InputError(f"{last}: saved with a different config; resume with the same config or another --out")
        self.model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model/")})
        _restore_optimizer(self.opt, tensors)
        torch.set_rng_state(tensors["extra/rng/torch"])
        self.step = int(meta["metadata"]["step"])
        self.best = float(meta["metadata"]["best_M-F"])
        return True

    def run(self, progress: bool = True, stop_after: int | None = None) -> dict:
        """Train up to ``optim.steps`` (or ``stop_after`` more steps, saving ``last`` when stopping early)."""
        from tqdm import tqdm

        log = (self.out / "log.jsonl").open("a", encoding="utf-8")
        cfg = self.cfg
        bar = tqdm(total=cfg.optim.steps, initial=self.step, disable=not progress, file=sys.stderr, desc="train")
        t0 = time.time()
        end = cfg.optim.steps if stop_after is None else min(cfg.optim.steps, self.step + stop_after)
        try:
            while self.step < end:
                stats = self.train_step(self._batch(self.step))
                self.step += 1
                bar.update(1)
                bar.set_postfix(loss=f"{stats['loss']:.3f}")
                if self.step % cfg.log_every == 0 or self.step == end:
                    log.write(json.dumps({"step": self.step, "time_s": round(time.time() - t0, 2), **stats}) + "\n")
                    log.flush()
                if self.step % cfg.val_every == 0 or self.step == cfg.optim.steps:
                    result = self.evaluate()
                    log.write(json.dumps({"step": self.step, "val": {k: result[k] for k in ("M-F", "Detect", "C-F")}}) + "\n")
                    log.flush()
                    if result["M-F"] > self.best:
                        self.best = result["M-F"]
                        self.save("best", {"val": {k: result[k] for k in ("M-F", "Detect", "C-F")}})
                if self.step % cfg.checkpoint_every == 0 or self.step in (cfg.optim.steps, end):
                    self.save("last")
        finally:
            bar.close()
            log.close()
        return {"step": self.step, "best_M-F": self.best}
