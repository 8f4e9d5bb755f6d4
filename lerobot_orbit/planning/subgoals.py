"""Subgoals for a far goal, chained through states the data visited.

The model plans 25 steps; gym-pusht's fixed goal is hundreds of steps and a precise pose away,
and from far off no 25-step plan moves the block towards it. The recorded states are a map of
what can be done: each episode's consecutive states are one stretch of pushing apart (`stride`
env steps), and two states whose blocks lie in the same place differ only by where the agent is,
which it can walk between (at `agent_speed` pixels a step). A shortest path over that graph
from the states that share the current block's place to the ones that share the goal's gives a
chain of states; the planner aims at the first one at least one planning horizon away, and
plans straight at the goal once the block is near it.

Plain tensors (the PushT keypoint geometry is the caller's): `state_graph` builds edge costs in
env steps, `shortest_chain` is Dijkstra from weighted sources to a target set.
"""

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class SubgoalConfig:
    """Fixed goal, keypoint encoders: subgoals chained through recorded states
    (`--policy.planner.control.subgoals.X`)."""

    # Recorded states kept in the checkpoint for the search; 0 turns subgoals off.
    states: int = 0
    # Env steps between consecutive recorded states of an episode.
    stride: int = 10
    # Two states whose blocks lie within this mean keypoint distance (pixels) are linked by a walk.
    link_px: float = 15.0
    # Targets: states whose block is within this of the goal; nearer than it, plan at the goal itself.
    reach_px: float = 40.0
    # The agent's walking speed (pixels per env step) that prices a walk.
    agent_speed: float = 20.0
    # Alignment near the goal (block within reach_px): read the cost this many env steps ahead
    # instead of the whole horizon, where the model is most accurate; 0 keeps the horizon.
    # Applies with or without a subgoal bank.
    align_steps: int = 0
    # Alignment, keypoint cost: weight of the success test's own term, 100 x (1 - the predicted
    # block's coverage of the goal's area); at 1 a point of coverage weighs as a pixel (0: off).
    align_coverage: float = 0.0
    # Alignment: the refinement rounds' perturbation (action units) instead of control.refine_std
    # (0 keeps it): a finer search close in.
    align_refine_std: float = 0.0
    # Alignment, keypoint cost: weight of the predicted agent's distance (pixels) to the push point,
    # where it stands to push the block's worst-placed outline point towards the goal pose (the
    # environment adapter's `push_point`, from the block where it lies now), in place of
    # `control.approach_weight`'s pull to the block's centre (0: off).
    align_push_weight: float = 0.0
    # Alignment: push windows the planner scores beside each decision's rounds, the data's own pose
    # pushes towards the goal from where the block and agent are (the adapter's `push_windows`;
    # 0: none).
    align_push_windows: int = 0
    # Alignment: score a candidate by its best hop up to the deadline instead of its last, since
    # the success test holds at any step (a push through the goal pose succeeds as it passes).
    align_every_hop: bool = False
    # Alignment: execute this many env steps of a plan before replanning instead of
    # planner.n_action_steps (0 keeps it): more feedback close in. In a batch, while any row aligns.
    align_action_steps: int = 0
    # Alignment: a plan whose targets stay farther than this from the block's outline (pixels;
    # PushT's agent radius is 15) leaves the block where it is until they first come that near,
    # whatever the model predicts (the environment adapter's `first_reach`): close in, the model
    # imagines moves of a few pixels the agent never makes, and the planner picks them (0: off).
    align_contact_reach: float = 0.0


class UnreachableGoalError(ValueError):
    """No chain of recorded states leads from the sources to any target."""


def distances_to(edges: Tensor, targets: Tensor) -> tuple[Tensor, Tensor]:
    """Dijkstra towards a target set: every node's cheapest cost to reach a target, and its next hop.

    Args:
        edges: (N, N) cost of the edge i -> j (inf where there is none; costs >= 0).
        targets: (N,) bool.
    Returns:
        (dist (N,) float64, inf where no target is reachable; next_hop (N,), -1 at targets and
        unreachable nodes). Computed once per goal; each decision then costs O(N).
    """
    n = edges.shape[0]
    if edges.shape != (n, n) or targets.shape != (n,):
        raise ValueError(
            f"need edges (N, N) and targets (N,); got {tuple(edges.shape)}, {tuple(targets.shape)}."
        )
    inf = float("inf")
    into = edges.double().T  # into[i, j]: the edge j -> i
    dist = torch.where(targets, 0.0, inf).double()
    next_hop = torch.full((n,), -1, dtype=torch.long)
    done = torch.zeros(n, dtype=torch.bool)
    for _ in range(n):
        open_dist = dist.masked_fill(done, inf)
        i = int(open_dist.argmin())
        if open_dist[i] == inf:
            break
        done[i] = True
        through = dist[i] + into[i]
        better = (through < dist) & ~done
        dist = torch.where(better, through, dist)
        next_hop[better] = i
    return dist, next_hop


def shortest_chain(edges: Tensor, source_cost: Tensor, targets: Tensor) -> tuple[list[int], float]:
    """The cheapest chain from any source to any target (see `distances_to`).

    Args:
        source_cost: (N,) cost of starting at node i (inf: not a source).
    Returns:
        (nodes of the chain, from its source to its target; its total cost).
    Raises:
        UnreachableGoalError: no target is reachable from a source.
    """
    dist, next_hop = distances_to(edges, targets)
    return chain_from(dist, next_hop, source_cost)


def chain_from(dist: Tensor, next_hop: Tensor, source_cost: Tensor) -> tuple[list[int], float]:
    """The chain from the best source, given `distances_to`'s answer for the goal."""
    total = source_cost.double() + dist
    start = int(total.argmin())
    if total[start] == float("inf"):
        raise UnreachableGoalError("no recorded chain of states leads to the goal.")
    chain = [start]
    while next_hop[chain[-1]] >= 0:
        chain.append(int(next_hop[chain[-1]]))
    return chain, float(total[start])


def block_distance(a: Tensor, b: Tensor) -> Tensor:
    """Mean keypoint distance (pixels) between every block of a (N, K, 2) and of b (M, K, 2): (N, M)."""
    return (a[:, None] - b[None]).norm(dim=-1).mean(-1)


def state_graph(
    block: Tensor, agent: Tensor, episode: Tensor, stride: int, link_px: float, agent_speed: float
) -> Tensor:
    """Edge costs (N, N) in env steps over recorded states, in recording order.

    Args:
        block: (N, K, 2) block keypoints; agent: (N, 2) agent xy; episode: (N,) episode ids of
            states recorded every `stride` env steps.
        link_px: two states whose blocks are within this mean keypoint distance are linked by a
            walk of the agent, costing its distance / `agent_speed` steps (plus one).
    """
    n = len(block)
    edges = torch.full((n, n), float("inf"))
    same_place = block_distance(block, block) < link_px
    walk = (agent[:, None] - agent[None]).norm(dim=-1) / agent_speed + 1.0
    edges = torch.where(same_place, walk, edges)
    nxt = torch.arange(n - 1)
    follows = episode[1:] == episode[:-1]
    edges[nxt[follows], nxt[follows] + 1] = torch.minimum(
        edges[nxt[follows], nxt[follows] + 1], torch.tensor(float(stride))
    )
    edges.fill_diagonal_(float("inf"))
    return edges
