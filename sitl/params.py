"""The plant's parameters: the truth the simulator integrates."""

from dscquad.vehicle_params import QuadrotorParams as PlantParams

__all__ = ["PlantParams"]
