"""Evaluation: metrics (pure functions), tables, and the evaluator behind ``colman eval``."""
