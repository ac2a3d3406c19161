"""How strongly each --text-feature reaches the policy's LSTM, and whether the policy's input path learns from it.

On frames of the embedded training living rooms (a random walk with the TV placed at random, both agents' frames;
"is the TV visible to this agent" as the label), for random-init CLIPs (no weights can be fetched here):

- ``scale``: colman.policies.input_scales, the across-frame std of the visual block's share of the LSTM's gate
  pre-activations, for each text feature, against the same CLIP's image embedding (text off) as the baseline;
- ``gain``: colman.policies.input_scale.probe, the share of the constant guess's held-out log-loss the policy's input
  path (agent embedding, LSTMCell, read-out, the trainer's Adam) learns away in 175 updates (3 seeds), against the
  image embedding's.

With ``--clip-checkpoint`` (a ``clip_best.pt`` of ``colman finetune-clip``) the fine-tuned CLIP is measured instead,
``standardised`` too (its statistics are in the checkpoint); bench/results/text_feature-finetuned.json.

    python bench/text_feature.py [--frames 240] [--clip colman-clip-s]
    python bench/text_feature.py --clip-checkpoint studies/encoders/runs/finetune/clip_best.pt
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from _common import Bench
from colman.config import ModelConfig
from colman.finetune.models import PACKAGED_CONFIGS
from colman.policies import build_model
from colman.policies.input_scale import input_scales, probe
from colman.tasks.env import make_env

KINDS = ("similarity", "logits", "softmax")  # standardised needs a fine-tuned checkpoint's statistics


def walk(size: int, n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(``n`` distinct frame pairs ``[n, 2, size, size, 3]``, TV visible ``[n, 2]``) of a random walk."""
    env = make_env(scenes="living-train", size=size, seed=seed)
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    frames, labels, seen = [], [], set()
    try:
        while len(frames) < n:
            pair = np.stack([obs[a]["rgb"] for a in env.possible_agents])
            if pair.tobytes() not in seen:
                seen.add(pair.tobytes())
                frames.append(pair)
                labels.append([bool(infos[a]["tv_visible"]) for a in env.possible_agents])
            obs, _, term, trunc, infos = env.step({a: int(rng.integers(0, 5)) for a in env.agents})
            if any(term.values()) or any(trunc.values()) or rng.random() < 0.1:
                obs, infos = env.reset()
    finally:
        env.close()
    return torch.from_numpy(np.stack(frames)), torch.tensor(labels)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=240, help="distinct frame pairs of the walk")
    ap.add_argument("--clip", default="colman-clip-s", help="a packaged or registered open_clip config")
    ap.add_argument("--clip-checkpoint", default=None, help="a fine-tuned CLIP (colman finetune-clip's clip_best.pt)")
    args = ap.parse_args()
    import open_clip

    open_clip.add_model_config(PACKAGED_CONFIGS)
    bench = Bench("text_feature-finetuned" if args.clip_checkpoint else "text_feature")
    clip = {"encoder": "clip", "clip_model": args.clip, "clip_checkpoint": args.clip_checkpoint}
    kinds = (*KINDS, "standardised") if args.clip_checkpoint else KINDS
    label = "finetuned" if args.clip_checkpoint else args.clip
    torch.manual_seed(0)
    size = build_model(ModelConfig(**clip)).input_size
    frames, tv = walk(size, args.frames)
    print(f"{len(frames)} frame pairs at {size} px, TV visible in {float(tv.float().mean()):.2f} of the frames")
    flat_tv = tv.reshape(-1)

    def measure(**model: object) -> tuple[float, float]:
        torch.manual_seed(0)
        m = build_model(ModelConfig(**model))
        scale = input_scales(m, frames)["visual"]
        with torch.no_grad():
            feats = m.encode(frames).reshape(len(flat_tv), -1)
        gain = float(np.mean([probe(feats, flat_tv, steps=175, seed=s)["gain"] for s in range(3)]))
        return scale, gain

    image = measure(**clip)
    bench.report(f"{label}.image.scale", image[0], "gate-std")
    bench.report(f"{label}.image.gain", image[1], "of-log-loss")
    for kind in kinds:
        scale, gain = measure(**clip, text=True, text_feature=kind)
        bench.compare(f"{label}.{kind}.scale", scale, image[0], "gate-std")
        bench.compare(f"{label}.{kind}.gain", gain, image[1], "of-log-loss")
    frames, tv = walk(84, args.frames)  # the CNN on its own 84 px frames of the same walk
    flat_tv = tv.reshape(-1)
    cnn = measure(encoder="cnn")
    bench.report("cnn.scale", cnn[0], "gate-std")
    bench.report("cnn.gain", cnn[1], "of-log-loss")
    print(f"saved {bench.save()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
