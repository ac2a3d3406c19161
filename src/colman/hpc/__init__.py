"""Ship colman to a SLURM cluster: a container definition, a prefetch step, job scripts, a copy script.

``pack.write_bundle`` is the one entry point of ``colman hpc-pack``; ``prefetch.prefetch`` is the one of
``colman hpc-prefetch`` (what the bundle's prefetch.sh runs where there is internet).
"""
