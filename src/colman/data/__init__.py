"""The CLIP dataset: collection (:mod:`.collect`, :mod:`.plan`, :mod:`.labels`), the on-disk format
(:mod:`.dataset`), reading for training (:mod:`.reader`) and splits (:mod:`.splits`)."""
