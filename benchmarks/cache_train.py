"""Training steps of orbit_wm on a latent cache folder, for `run.py`'s memory figure.

    python benchmarks/cache_train.py CACHE_DIR STEPS BATCH

Prints one JSON line: steps/s (after 10 warm-up steps) and the process's peak RSS.
"""

import json
import resource
import sys
import time

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_orbit.latents.cache import load_cache
from lerobot_orbit.latents.encoders import EncoderConfig, FrozenEncoder
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig
from lerobot_orbit.policies.orbit_wm.modeling_orbit_wm import OrbitWMPolicy


class CachedOnly(FrozenEncoder):
    """Stands in for the ViT-H the cache came from: training reads the cache, never the encoder."""

    def __init__(self, dim):
        super().__init__()
        self.latent_dim, self.input_keys = dim, ("observation.image",)

    def fingerprint(self):
        return {"encoder": "synthetic"}


path, steps, batch = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
cache = load_cache(path)
cfg = OrbitWMConfig(device="cpu", encoder=EncoderConfig(name="ijepa"), latent_cache=path, horizon_s=2.0)
cfg.input_features = {
    "observation.state": PolicyFeature(FeatureType.STATE, (2,)),
    "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 96, 96)),
}
cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
stats = {k: {"mean": np.zeros(2), "std": np.ones(2)} for k in ("action", "observation.state")}
policy = OrbitWMPolicy(cfg, dataset_stats=stats, encoder=CachedOnly(cache.latent_dim))
opt = torch.optim.Adam(policy.parameters(), lr=1e-4)
gen = torch.Generator().manual_seed(0)
t = cfg.window_points
start = None
for step in range(steps):
    if step == 10:
        start = time.perf_counter()
    b = {"index": torch.randint(0, len(cache), (batch,), generator=gen)}
    b.update({f"action.{v}": torch.randn(batch, t, 2, generator=gen) for v in ("abs", "rel")})
    loss, _ = policy.forward(b)
    opt.zero_grad()
    loss.backward()
    opt.step()
rate = (steps - 10) / (time.perf_counter() - start)
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"steps_per_s": rate, "peak_rss_mb": peak_mb}))
