"""Procedural map sources: seeded floor plans that look like the KTH and HouseExpo datasets."""

from senseexpo_gym.generators.floorplan import FLOOR_PLAN_PRESETS, FloorPlanConfig, generate_floor_plan

__all__ = ["FLOOR_PLAN_PRESETS", "FloorPlanConfig", "generate_floor_plan"]
