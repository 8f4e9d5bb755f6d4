"""Circular shift: a signal on a ring of 16 points and the same signal rotated.

Sample: a sum of three Gaussian bumps at random positions and heights on the ring, plus noise;
target: the power of its first two Fourier modes, |X_1|^2 + 0.5 |X_2|^2 (shift-invariant).
Views: the signal rolled by a random shift, K = 8. Parity is read through quadratic monomials of
the view (the target is a quadratic form). One shifted view cannot be recovered from another
without the shift, so the family is admissible as a quotient, not a bijection.
"""

import torch
from _run import main

K, D = 8, 16


def quadratic(x: torch.Tensor) -> torch.Tensor:
    i, j = torch.triu_indices(x.shape[-1], x.shape[-1])
    return x[..., i] * x[..., j]


def build(n: int, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    grid = torch.arange(D, dtype=torch.float64)
    centres = D * torch.rand(n, 3, 1, generator=g, dtype=torch.float64)
    dist = torch.remainder(grid - centres + D / 2, D) - D / 2
    heights = torch.rand(n, 3, 1, generator=g, dtype=torch.float64)
    x = (heights * torch.exp(-0.5 * (dist / 1.5) ** 2)).sum(1) + 0.05 * torch.randn(
        n, D, generator=g
    ).double()
    spectrum = torch.fft.fft(x).abs() ** 2
    target = spectrum[:, 1] + 0.5 * spectrum[:, 2]
    shifts = torch.cat([torch.zeros(1, n, dtype=torch.long), torch.randint(0, D, (K - 1, n), generator=g)])
    idx = (torch.arange(D) + shifts[..., None]) % D  # (K, N, D)
    views = torch.gather(x.expand(K, n, D), 2, idx)
    return {"views": views, "target": target, "lift": quadratic}


if __name__ == "__main__":
    main("circular_shift", "gauge", build)
