"""senseexpo_gym: SenseExpo map-prediction exploration as Gymnasium environments.

``import senseexpo_gym`` registers ``SenseExpo-v0`` (procedural floor plans) and the
per-dataset variants (``SenseExpo-KTH-v0``, ``SenseExpo-HouseExpo-v0``, ``SenseExpo-MRPB-v0``, ...).
"""

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.envs.registration import ENV_SPECS, register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["FREE", "OCCUPIED", "UNKNOWN", "OccupancyGrid", "Pose", "ENV_SPECS", "__version__"]
