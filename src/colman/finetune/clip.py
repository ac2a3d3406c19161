"""``colman finetune-clip``: supervised fine-tuning of an open_clip model on a collected dataset (paper II-C).

One step: image features of a batch and text features of the 50 prompts "a photo of a <class>" -> both
L2-normalised -> cosine similarities times the logit scale -> softmax over the classes -> cross-entropy against
the soft target (each class's share of the frame's visible pixels). The public COLMAN code fed unnormalised dot
products without the logit scale and a softmaxed binary presence vector; we do what the paper describes.

With a frozen trunk (``--freeze all-but-last`` or ``N``) the frozen part of both towers runs once per image and
per prompt before training (:mod:`colman.finetune.towers`) and every epoch trains the head from that cache;
``--no-cache`` runs the plain loop through the whole model each step (the same function, the bench's baseline).

Flow: verify + index the dataset -> build the model -> freeze -> (cache) -> score val at epoch 0 (the start
model) -> epochs of training, val every ``eval_every`` -> the best checkpoint by val loss -> val and test
metrics of the best model -> metrics.json, TensorBoard, checkpoint.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

import colman
from colman.classes import CLASSES, prompts
from colman.config.finetune import FinetuneConfig
from colman.config.settings import FinetuneSettings
from colman.data.dataset import manifest_digest
from colman.data.reader import FrameIndex, ImageStore, open_index
from colman.encoders.clip import clip_preprocess
from colman.encoders.clip_load import preprocess_record
from colman.errors import ConfigError, DataError, RunExistsError
from colman.finetune.metrics import soft_cross_entropy, split_metrics
from colman.finetune.models import build_model
from colman.finetune.towers import TowerSplit, logits
from colman.tablefit import duration
from colman.threads import available_cpus, use_threads
from colman.tracking.atomic import atomic_torch_save, atomic_write_json
from colman.tracking.run import open_run

CHECKPOINT = "clip_best.pt"
PROMPT_TEMPLATE = "a photo of a {}"
_CHECKPOINT_EVERY_S = 60.0
_MEMORY_CACHE_BYTES = 4 << 30  # larger trunk caches go to a memory-mapped file in the run directory


@dataclass
class FinetuneResult:
    checkpoint: Path
    best_epoch: int
    metrics: dict[str, Any]


class _Features:
    """Image and text features for rows of the index, from the trunk cache or through the whole model."""

    def __init__(self, split: TowerSplit, index: FrameIndex, pre: dict[str, Any], tokens: torch.Tensor, device: torch.device, cfg: FinetuneConfig, run_dir: Path, log: Callable[[str], None]) -> None:  # fmt: skip
        self.split, self.pre, self.tokens, self.device = split, pre, tokens.to(device), device
        self.store = ImageStore(index)
        self.cached = cfg.cache and split.cached
        self.plain = not cfg.cache
        self.cache_seconds = 0.0
        self.cache_file: Path | None = None
        if self.cached:
            t0 = time.perf_counter()
            self._build_cache(index, cfg, run_dir, log)
            self.cache_seconds = time.perf_counter() - t0

    def _images(self, rows: np.ndarray) -> torch.Tensor:
        return clip_preprocess(torch.from_numpy(self.store.get(rows)).to(self.device).permute(0, 3, 1, 2), self.pre)

    @torch.no_grad()
    def _build_cache(self, index: FrameIndex, cfg: FinetuneConfig, run_dir: Path, log: Callable[[str], None]) -> None:
        dtype = np.float16 if cfg.cache_dtype == "float16" else np.float32
        rows = np.arange(len(index))
        probe = self.split.image_trunk(self._images(rows[:1]))
        shape = (len(index), *probe.shape[1:])
        nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
        if nbytes > _MEMORY_CACHE_BYTES:
            path = run_dir / "cache" / "image_trunk.npy"
            path.parent.mkdir(parents=True, exist_ok=True)
            self.image_cache: Any = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=shape)
            self.cache_file = path
            log(f"trunk cache: {nbytes / 2**30:.1f} GiB in {path}")
        else:
            self.image_cache = np.empty(shape, dtype=dtype)
        bs, t0 = max(cfg.batch_size, 64), time.perf_counter()
        for k in range(0, len(rows), bs):
            sel = rows[k : k + bs]
            self.image_cache[sel] = self.split.image_trunk(self._images(sel)).float().cpu().numpy().astype(dtype)
            if k == 0 and len(rows) > len(sel):  # the first batch measures the rate: say what the whole cache costs
                rate = len(sel) / max(time.perf_counter() - t0, 1e-9)  # (ViT-B-32 on 2 CPU cores: ~6 frames/s)
                log(f"caching the frozen trunk of {len(rows)} frames: about {duration(len(rows) / rate)} at "
                    f"{rate:.1f} frames/s")  # fmt: skip
        self.text_cache = self.split.text_trunk(self.tokens)

    def close(self) -> None:
        """Drop a file-backed trunk cache (tens of GB for big models and datasets; recomputed by any new run)."""
        if self.cache_file is not None:
            self.image_cache = None
            self.cache_file.unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                self.cache_file.parent.rmdir()
            self.cache_file = None

    def image(self, rows: np.ndarray) -> torch.Tensor:
        if self.cached:
            cache = torch.from_numpy(np.asarray(self.image_cache[rows]))
            return self.split.image_head(cache.to(self.device, torch.float32))
        return self.split.model.encode_image(self._images(rows))

    def text(self) -> torch.Tensor:
        if self.cached:
            return self.split.text_head(self.text_cache, self.tokens)
        if self.plain:  # --no-cache: exactly open_clip's encode_text (the bench's baseline loop)
            return self.split.model.encode_text(self.tokens)
        return self.split.text_full(self.tokens)


def _device(choice: str) -> torch.device:
    if choice == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda but no CUDA GPU is visible; pass --device cpu or auto")
    return torch.device("cuda" if choice != "cpu" and torch.cuda.is_available() else "cpu")


def make_optimizer(params: list[torch.nn.Parameter], cfg: FinetuneConfig) -> torch.optim.Optimizer:
    """AdamW, or SGD with ``cfg.momentum`` (the COLMAN code: SGD, momentum 0.2)."""
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)


def _schedule(opt: torch.optim.Optimizer, cfg: FinetuneConfig, total: int) -> torch.optim.lr_scheduler.LambdaLR:
    warm = max(1, int(0.05 * total))

    def factor(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        if cfg.schedule == "constant":
            return 1.0
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - warm) / max(1, total - warm))))

    return torch.optim.lr_scheduler.LambdaLR(opt, factor)


@torch.no_grad()
def evaluate(model: torch.nn.Module, feats: _Features, rows: np.ndarray, targets: torch.Tensor, batch: int) -> dict[str, float]:  # fmt: skip
    """Metrics of the current model on ``rows`` (loss, top1, top5, map)."""
    model.eval()
    text = feats.text()
    out = [logits(model, feats.image(rows[k : k + batch]), text).float().cpu() for k in range(0, len(rows), batch)]
    lg = torch.cat(out) if out else torch.zeros(0, len(CLASSES))
    return split_metrics(lg, targets[rows].cpu())  # the logits were gathered on the CPU (targets may be on CUDA)


@torch.no_grad()
def text_feature_stats(model: torch.nn.Module, feats: _Features, rows: np.ndarray, batch: int) -> dict[str, Any]:
    """Per class, the mean and std over ``rows`` (the train split) of each text feature RL can read
    (colman.encoders.clip.text_feature): what ``--text-feature standardised`` divides by, and what docs/models.md
    reports of a CLIP. A std of 0 (a class the model never tells apart) is stored as 1e-8."""
    model.eval()
    text = feats.text().float()
    parts: dict[str, list[torch.Tensor]] = {"similarity": [], "logits": [], "softmax": []}
    for k in range(0, len(rows), batch):
        img = feats.image(rows[k : k + batch]).float()
        lg = logits(model, img, text).float()
        for name, v in (("similarity", img @ text.T), ("logits", lg), ("softmax", torch.softmax(lg, dim=-1))):
            parts[name].append(v.cpu())
    out: dict[str, Any] = {"frames": int(len(rows))}
    for name, vs in parts.items():
        v = torch.cat(vs)
        out[name] = {"mean": v.mean(0), "std": v.std(0, correction=0).clamp_min(1e-8)}
    return out


def finetune_clip(
    cfg: FinetuneConfig,
    run: Any,
    *,
    seed: int,
    index: FrameIndex | None = None,
    built: tuple[torch.nn.Module, str, str] | None = None,
    log: Callable[[str], None] = print,
) -> FinetuneResult:
    """Fine-tune per ``cfg`` inside an open run (its directory gets the checkpoint, metrics and TensorBoard logs).

    index: the dataset's frame index when the caller has already opened (and verified) it.
    built: the result of :func:`~colman.finetune.models.build_model` when the caller has already built the model.
    """
    _check_data_folder(cfg)
    use_threads(cfg.threads or available_cpus())  # batched training: every CPU the process may use
    device = _device(cfg.device)
    if index is None:
        index = open_index(cfg.dataset, verify=True, checksums=cfg.verify, split_by=cfg.split_by)
    counts = index.counts()
    for s in ("train", "val", "test"):
        if counts[s] == 0:
            raise DataError(f"the {s} split of {cfg.dataset} is empty ({counts}); collect more scenes or frames")
    if not index.manifest.get("complete", False):
        log(
            f"note: {cfg.dataset} is unfinished (its colman collect was interrupted); training on the "
            f"{len(index)} labelled frames collected so far (resume the collection to get all of them)"
        )
    log(
        f"data: {counts['train']} train, {counts['val']} val, {counts['test']} test frames ({index.unlabelled} unlabelled left out)"
    )
    model, name, source = built or build_model(cfg.model, cfg.pretrained, seed)
    pre = preprocess_record(model)
    import open_clip  # start-up time: open_clip (and torch) load only for CLIP

    tokens = open_clip.get_tokenizer(name)(prompts(PROMPT_TEMPLATE))
    split = TowerSplit(model, cfg.freeze)
    params = split.apply_freeze()
    model.to(device)
    n_train_params = sum(p.numel() for p in params)
    log(f"model: {name} from {source}; freeze {cfg.freeze}: {n_train_params:,} trainable parameters")
    feats = _Features(split, index, pre, tokens, device, cfg, run.dir, log)
    if feats.cached:
        log(f"trunk cache of {len(index)} frames and {len(tokens)} prompts built in {feats.cache_seconds:.1f} s")
    targets = torch.from_numpy(index.targets).to(device)
    train_rows, val_rows, test_rows = (index.indices(s) for s in ("train", "val", "test"))
    steps_per_epoch = math.ceil(len(train_rows) / cfg.batch_size)
    opt = make_optimizer(params, cfg)
    sched = _schedule(opt, cfg, steps_per_epoch * cfg.epochs)
    gen = torch.Generator().manual_seed(seed)
    eval_bs = max(64, cfg.batch_size)

    initial = evaluate(model, feats, val_rows, targets, eval_bs)
    run.log(0, {f"val/{k}": v for k, v in initial.items() if k in ("loss", "top1", "top5", "map")})
    log(f"epoch 0 (start model): val loss {initial['loss']:.4f} top1 {initial['top1']:.3f} mAP {initial['map']:.3f}")
    # the start model is a candidate too: if no epoch beats its val loss, fine-tuning only hurt, and it is the best
    best: dict[str, Any] = {"loss": initial["loss"], "epoch": 0, "val": initial}
    best_state = copy.deepcopy({k: v.detach().cpu() for k, v in model.state_dict().items()})
    history: list[dict[str, Any]] = []
    ckpt_path = run.path(CHECKPOINT)
    train_seconds = 0.0
    meta = _checkpoint_meta(cfg, name, pre, source, index)
    unsaved, last_save = False, time.monotonic()

    def save_best() -> None:
        nonlocal unsaved, last_save
        metrics = {"val": best["val"]}
        # an interim save (once a minute, or on an interrupt) has no text-feature statistics: "complete" says so
        atomic_torch_save({**meta, "state_dict": best_state, "epoch": best["epoch"], "epochs": cfg.epochs,
                           "metrics": metrics, "complete": False}, ckpt_path)  # fmt: skip
        unsaved, last_save = False, time.monotonic()

    try:
        for epoch in range(1, cfg.epochs + 1):
            model.train()
            t0 = time.perf_counter()
            perm = train_rows[torch.randperm(len(train_rows), generator=gen).numpy()]
            total, n = 0.0, 0
            for k in range(0, len(perm), cfg.batch_size):
                rows = perm[k : k + cfg.batch_size]
                loss = soft_cross_entropy(logits(model, feats.image(rows), feats.text()), targets[rows])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(rows)
                n += len(rows)
            dt = time.perf_counter() - t0
            train_seconds += dt
            row: dict[str, Any] = {
                "epoch": epoch,
                "train/loss": total / n,
                "perf/frames_per_s": n / dt,
                "lr": sched.get_last_lr()[0],
            }
            if epoch % cfg.eval_every == 0 or epoch == cfg.epochs:
                val = evaluate(model, feats, val_rows, targets, eval_bs)
                row.update({f"val/{k}": v for k, v in val.items() if k in ("loss", "top1", "top5", "map")})
                if val["loss"] < best["loss"]:
                    best = {"loss": val["loss"], "epoch": epoch, "val": val}
                    best_state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
                    unsaved = True
                    # the best checkpoint goes to disk at most once a minute (a ViT-B-32 one is 600 MB), always at
                    # the end, and on an interrupt; in between the best state is kept in memory
                    if time.monotonic() - last_save > _CHECKPOINT_EVERY_S:
                        save_best()
            history.append(row)
            run.log(epoch, {k: v for k, v in row.items() if k != "epoch"})
            log(
                f"epoch {epoch}: train loss {row['train/loss']:.4f}"
                + (f", val loss {row['val/loss']:.4f} mAP {row['val/map']:.3f}" if "val/loss" in row else "")
            )
        # scoring the best model can take minutes on big splits: an interrupt there must keep it too
        model.load_state_dict(best_state)
        val, test = (evaluate(model, feats, r, targets, eval_bs) for r in (val_rows, test_rows))
        stats = text_feature_stats(model, feats, train_rows, eval_bs)
        final = {**meta, "state_dict": best_state, "epoch": best["epoch"], "epochs": cfg.epochs,
                 "metrics": {"val": val, "test": test}, "text_feature_stats": stats, "complete": True}  # fmt: skip
        atomic_torch_save(final, ckpt_path)
        unsaved = False
    except KeyboardInterrupt:  # keep the best model so far
        if unsaved:
            save_best()
        raise
    finally:
        feats.close()
    run.log(cfg.epochs, {f"test/{k}": v for k, v in test.items() if k in ("loss", "top1", "top5", "map")})
    metrics = {
        "best_epoch": best["epoch"],
        "initial": {"val": initial},
        "val": val,
        "test": test,
        "history": history,
        "timing": {"cache_s": feats.cache_seconds, "train_s": train_seconds, "cached": feats.cached},
        "logit_scale": float(getattr(model, "logit_scale", torch.tensor(0.0)).detach().float().reshape(())),
        "trainable_parameters": n_train_params,
        "data": meta["data"],
    }
    atomic_write_json(run.path("metrics.json"), metrics)
    if best["epoch"] == 0:
        log("no epoch beat the start model's val loss: the checkpoint holds the start model (epoch 0)")
    log(
        f"best epoch {best['epoch']}: val loss {val['loss']:.4f} mAP {val['map']:.3f}; test loss {test['loss']:.4f} top1 {test['top1']:.3f} top5 {test['top5']:.3f} mAP {test['map']:.3f}"
    )
    groups = ", ".join(f"{k} {v:.3f}" for k, v in val["map_groups"].items())
    log(
        f"val mAP by class group: {groups}; logit scale exp({metrics['logit_scale']:.3f}) = {math.exp(metrics['logit_scale']):.1f}"
    )
    return FinetuneResult(ckpt_path, best["epoch"], metrics)


def _check_data_folder(cfg: FinetuneConfig) -> None:
    if not cfg.dataset:
        raise ConfigError("finetune-clip needs a dataset; pass --data DIR (a folder written by colman collect)")
    p = Path(cfg.dataset)
    if p.exists() and not p.is_dir():
        raise DataError(f"--data {p} is a file, not a folder; pass --data with a folder written by colman collect")
    if not p.is_dir():
        raise DataError(f"dataset folder {p} does not exist; pass --data with a folder written by colman collect")


def _checkpoint_meta(cfg: FinetuneConfig, name: str, pre: dict[str, Any], source: str, index: FrameIndex) -> dict[str, Any]:  # fmt: skip
    """The self-describing part of the checkpoint: everything needed to rebuild and use the encoder."""
    import open_clip  # start-up time: open_clip (and torch) load only for CLIP

    return {
        "format": "colman-finetune-clip",
        "version": 1,
        "open_clip_model": name,
        "open_clip_config": open_clip.get_model_config(name),
        "preprocess": pre,
        "classes": list(CLASSES),
        "prompts": prompts(PROMPT_TEMPLATE),
        "prompt_template": PROMPT_TEMPLATE,
        "freeze": cfg.freeze,
        "start_weights": source,
        "colman_version": colman.__version__,
        "data": {
            "dir": str(Path(cfg.dataset or "").resolve()),
            "manifest_sha256": manifest_digest(index.root),
            "split_by": cfg.split_by or index.manifest["split"]["by"],
            "frames": index.counts(),
        },
    }


def run_finetune(settings: FinetuneSettings, log: Callable[[str], None] = print) -> FinetuneResult:
    """``colman finetune-clip``: fine-tune inside a run (run dir, config.json, TensorBoard, emissions)."""
    cfg, run_cfg = settings.finetune, settings.run
    _check_data_folder(cfg)
    if run_cfg.name:  # open_run would suggest --resume, which finetune-clip does not have
        d = Path(run_cfg.runs_dir) / run_cfg.name
        if d.exists() and any(d.iterdir()):
            hint = (
                f" (finetune-clip does not resume: to continue from that run's model pass --pretrained {d / CHECKPOINT})"
                if (d / CHECKPOINT).is_file()
                else ""
            )
            raise RunExistsError(f"run {d} already exists; choose another --name{hint}")
    index = open_index(cfg.dataset, verify=True, checksums=cfg.verify, split_by=cfg.split_by)  # refuse bad data first
    seed = run_cfg.seed
    built = build_model(cfg.model, cfg.pretrained, seed)  # a missing download fails before a run directory exists
    with open_run("finetune-clip", settings, default_name="finetune-clip") as run:
        res = finetune_clip(cfg, run, seed=seed, index=index, built=built, log=log)
    log(f"checkpoint: {res.checkpoint} (load it with colman train --encoder clip --clip-checkpoint {res.checkpoint})")
    return res
