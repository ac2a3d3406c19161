"""colman: collaborative multi-agent visual navigation (the FurnLift task of the COLMAN paper)."""

__version__ = "0.1.0"
