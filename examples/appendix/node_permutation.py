"""Node permutation of a linear system A x = b: relabelling the nodes changes nothing physical.

Sample: a random weighted graph on 6 nodes, A = its Laplacian + 2 I (symmetric positive
definite), and a load b; target: the energy b^T A^-1 b (invariant under relabelling). Input:
the upper triangle of A and b; parity is read through quadratic monomials of it. Views: P A P^T
and P b for a random permutation P, K = 8.
Node labels are exchangeable: the family is admissible as a quotient.
"""

import torch
from _run import main
from circular_shift import quadratic

K, NODES = 8, 6


def features(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    i, j = torch.triu_indices(NODES, NODES)
    return torch.cat([a[..., i, j], b], -1)


def build(n: int, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    w = torch.rand(n, NODES, NODES, generator=g, dtype=torch.float64)
    w = torch.triu(w * (w > 0.5), 1)
    w = w + w.transpose(1, 2)
    a = torch.diag_embed(w.sum(-1)) - w + 2.0 * torch.eye(NODES, dtype=torch.float64)
    b = torch.randn(n, NODES, generator=g, dtype=torch.float64)
    target = (b * torch.linalg.solve(a, b)).sum(-1)
    perms = torch.stack(
        [torch.arange(NODES).expand(n, NODES)]
        + [torch.argsort(torch.rand(n, NODES, generator=g), -1) for _ in range(K - 1)]
    )
    p = torch.nn.functional.one_hot(perms, NODES).double()  # (K, N, NODES, NODES)
    views = features(p @ a @ p.transpose(-1, -2), (p @ b[..., None])[..., 0])
    return {"views": views, "target": target, "lift": quadratic}


if __name__ == "__main__":
    main("node_permutation", "exchangeability", build, n=4000)
