"""mic_sim.sim: MuJoCo physics check of motions (humanoid, retargeting, PD + residual tracking, scenes).

``from mic_sim.sim import SimulationCheck``; see :mod:`mic_sim.sim.check`. Never imports torch.
"""

from mic_sim.sim.check import Calibration, SimResult, SimulationCheck
from mic_sim.sim.scenes import Area, Barrier, CarriedObject, Scene, Wall

__all__ = ["SimulationCheck", "SimResult", "Calibration", "Scene", "Barrier", "Area", "Wall", "CarriedObject"]
