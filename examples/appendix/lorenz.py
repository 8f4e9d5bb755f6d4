"""Time origin on the Lorenz system: an autonomous flow does not care when the clock started.

Sample: a point on the Lorenz attractor (sigma 10, rho 28, beta 8/3); the predictor reads the
state after a 0.1 s warm-up and predicts the state 0.5 s later. Views: the same integration
(RK4, dt 0.01) on a time grid starting at t0 drawn from [0, 1000] s, K = 8; the step is
recomputed from the grid, t_{i+1} - t_i, as a clock-driven integrator does. The predictor
never sees t0, so the views differ by the round-off of the grid alone (the paper's control
axis: dispersion ~1e-12, bijective).
"""

import torch
from _run import main

K, DT, WARMUP, HORIZON = 8, 0.01, 10, 50


def lorenz(s: torch.Tensor) -> torch.Tensor:
    x, y, z = s.unbind(-1)
    return torch.stack([10.0 * (y - x), x * (28.0 - z) - y, x * y - 8.0 / 3.0 * z], -1)


def integrate(s: torch.Tensor, t0: torch.Tensor, steps: int) -> torch.Tensor:
    """RK4 from states s (N, 3) on the grids t0 + i dt (N,), steps taken as grid differences."""
    for i in range(steps):
        h = ((t0 + (i + 1) * DT) - (t0 + i * DT))[:, None]
        k1 = lorenz(s)
        k2 = lorenz(s + h / 2 * k1)
        k3 = lorenz(s + h / 2 * k2)
        k4 = lorenz(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def build(n: int, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    s = torch.randn(n, 3, generator=g, dtype=torch.float64) * 5 + torch.tensor([0.0, 0.0, 25.0]).double()
    s = integrate(s, torch.zeros(n, dtype=torch.float64), 1000)  # onto the attractor
    origins = torch.cat([torch.zeros(1, n), 1000 * torch.rand(K - 1, n, generator=g)]).double()
    views = torch.stack([integrate(s, t0, WARMUP) for t0 in origins])
    target = integrate(views[0], origins[0] + WARMUP * DT, HORIZON)
    return {"views": views, "target": target}


if __name__ == "__main__":
    main("lorenz", "gauge", build)
