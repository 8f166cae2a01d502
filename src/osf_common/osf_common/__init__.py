"""Pieces every osf-push package uses, so none of them lives in the simulator."""
