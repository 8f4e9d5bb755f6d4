"""lerobot-orbit: orbit-consistent action-conditioned world models for LeRobot."""

__version__ = "0.1.0"
