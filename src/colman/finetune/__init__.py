"""Supervised CLIP fine-tuning: the loop (:mod:`.clip`), the frozen-trunk split (:mod:`.towers`), model building
(:mod:`.models`) and metrics (:mod:`.metrics`)."""
