"""Training: returns and losses (pure), DAgger, the hogwild A3C pool, checkpoints."""
