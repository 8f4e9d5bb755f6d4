"""Angle wrap on a Kepler orbit: the mean anomaly M and M + 2 pi k are the same orbit phase.

Sample: eccentricity e in [0, 0.7] and mean anomaly M; target: the position (x, y) on the orbit
(semi-major axis 1) a fixed time later, M + 0.8, by Newton's method on Kepler's equation.
Featurisation: (sin M, cos M, e). Views: M + 2 pi k for k drawn from [-50, 50], K = 8. The
featurisation already removes the wrap, so the views differ by floating-point round-off alone
(the paper's control axis: dispersion ~1e-15, bijective).
"""

import math

import torch
from _run import main

K = 8


def kepler_position(mean_anomaly: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    """(N, 2) position on the ellipse at mean anomaly M (Kepler's equation E - e sin E = M)."""
    ecc = mean_anomaly.clone()
    for _ in range(50):
        ecc = ecc - (ecc - e * torch.sin(ecc) - mean_anomaly) / (1 - e * torch.cos(ecc))
    return torch.stack([torch.cos(ecc) - e, torch.sqrt(1 - e**2) * torch.sin(ecc)], -1)


def build(n: int, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    e = 0.7 * torch.rand(n, generator=g, dtype=torch.float64)
    m = 2 * math.pi * torch.rand(n, generator=g, dtype=torch.float64)
    wraps = torch.cat([torch.zeros(1, n), torch.randint(-50, 51, (K - 1, n), generator=g)]).double()
    phase = m + 2 * math.pi * wraps  # (K, N)
    views = torch.stack([torch.sin(phase), torch.cos(phase), e.expand(K, n)], -1)
    return {"views": views, "target": kepler_position(m + 0.8, e)}


if __name__ == "__main__":
    main("kepler", "gauge", build)
