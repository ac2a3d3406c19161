"""Thin CLI layer: one module per subcommand."""
