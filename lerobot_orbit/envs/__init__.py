"""The environments the project ships, each behind its adapter (`lerobot_orbit.core.adapters`):
`pusht/` (gym-pusht, 2-D, 10 fps) and `aloha/` (gym-aloha's bimanual transfer, 14-D, 50 fps).
Generic layers reach an adapter by name through the registry, never by importing this package."""
