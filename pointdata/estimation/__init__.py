"""Pointing estimation (PointingNet-E, set P): the multi-channel loader, metrics, the task, the pipeline."""
