from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig

__all__ = ["OrbitConfig", "OrbitWMConfig"]
