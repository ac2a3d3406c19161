"""Visual encoders: the trainable CNN and the frozen CLIP (with or without text), plus the frozen-encoder cache.

Every encoder maps uint8 frames ``[N, 3, H, W]`` to features ``[N, output_dim]`` and does its own normalisation.
CLIP modules are imported lazily so that CNN-only code never imports open_clip.
"""

from colman.encoders.base import Encoder, as_frames
from colman.encoders.cache import EmbeddingCache, frame_digest
from colman.encoders.cnn import CNNEncoder

__all__ = ["CNNEncoder", "EmbeddingCache", "Encoder", "as_frames", "frame_digest"]
