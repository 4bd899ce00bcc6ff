"""The synthetic rig, renderer and session writer (``pointdata synth``)."""

from .session import SynthConfig, synthesize

__all__ = ["SynthConfig", "synthesize"]
