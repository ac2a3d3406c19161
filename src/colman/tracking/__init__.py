"""Run directories, one writer per run, atomic writes, metric logs and emissions: what every job writes through."""
