"""mic-sim: Motion-Inference-as-Control reference implementation and physics-in-the-loop harness."""

__version__ = "0.1.0"
