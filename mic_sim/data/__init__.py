"""mic_sim.data: mocap archive readers -> canonical 20 fps joints + 263-d features -> dataset folder.

``mic-sim data prepare --mocap DIR --out DATA_DIR`` builds the folder; ``MotionDataset(DATA_DIR, split)``
reads it (docs/ARCHITECTURE.md, data/).
"""

from .dataset import Clip, MotionDataset

__all__ = ["Clip", "MotionDataset", "build_dataset"]


def build_dataset(*args, **kwargs):
    """See ``mic_sim.data.build.build_dataset`` (imported lazily: it pulls in the archive readers)."""
    from .build import build_dataset as _build

    return _build(*args, **kwargs)
