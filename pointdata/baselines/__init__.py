"""Reference baselines that run outside the main environment (see skeleton.py)."""
