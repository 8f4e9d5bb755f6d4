"""gym-pusht's coverage, the same on every run of the same episode.

gym-pusht 0.1 reads the block's shapes off `body.shapes`, a Python set ordered by the shapes'
memory addresses, so the two bars of the T enter shapely's MultiPolygon in an order that changes
from run to run, and the intersection's area (the coverage, the reward, the success test) then
differs in its last bits on about a third of the poses: a seeded episode replayed with the very
same actions reported another `max_coverage`. `ordered_coverage` is gym-pusht's own computation
with the shapes in the order the env created them (`_block_shapes`); `pin_coverage_order`
installs it on `PushTEnv`, which the project's simulator helpers and the plugin (so stock
`lerobot-eval`) do on import. Values agree with gym-pusht's to float rounding.
"""

from gym_pusht.envs.pusht import PushTEnv, pymunk_to_shapely


def ordered_coverage(env: PushTEnv) -> float:
    """The share of the goal's area the block covers, the block's shapes in creation order."""
    goal = pymunk_to_shapely(env.get_goal_pose_body(env.goal_pose), env._block_shapes)
    block = pymunk_to_shapely(env.block, env._block_shapes)
    return goal.intersection(block).area / goal.area


def pin_coverage_order() -> None:
    """Make every PushTEnv compute its coverage with `ordered_coverage` (idempotent)."""
    PushTEnv._get_coverage = ordered_coverage
