import json
import multiprocessing as mp

import numpy as np
import pytest
import torch
from torch.testing import assert_close
from transformers import Dinov2Config, IJepaConfig

from lerobot_orbit.datasets.reading import open_dataset
from lerobot_orbit.latents.cache import CacheMismatchError, LatentCache, get_or_build, load_cache
from lerobot_orbit.latents.encode import cache_fingerprint, encode_dataset
from lerobot_orbit.latents.encoders import HFVisionEncoder, KeypointEncoder, pool_tokens


def tiny_ijepa():
    return IJepaConfig(
        hidden_size=32,
        num_hidden_layers=6,
        num_attention_heads=2,
        intermediate_size=64,
        image_size=32,
        patch_size=8,
    )


def test_keypoint_encoder_is_fixed_affine():
    enc = KeypointEncoder()
    frames = {
        "observation.environment_state": torch.full((2, 16), 256.0),
        "observation.state": torch.tensor([[384.0, 128.0], [256.0, 256.0]]),
    }
    z = enc(frames)
    assert z.shape == (2, 18)
    assert_close(z[:, :16], torch.zeros(2, 16))
    assert_close(z[0, 16:], torch.tensor([1.0, -1.0]))
    assert not any(p.requires_grad for p in enc.parameters())


def test_pooling_hand_computation():
    tokens = torch.tensor([[[9.0, 9.0], [1.0, 2.0], [3.0, 6.0]]])  # CLS first
    assert_close(pool_tokens(tokens, "mean_std", has_cls=True), torch.tensor([[2.0, 4.0, 1.0, 2.0]]))
    assert_close(pool_tokens(tokens, "mean", has_cls=False), torch.tensor([[13 / 3, 17 / 3]]))
    assert_close(pool_tokens(tokens, "cls", has_cls=True), torch.tensor([[9.0, 9.0]]))
    with pytest.raises(ValueError, match="CLS"):
        pool_tokens(tokens, "cls", has_cls=False)


@pytest.mark.parametrize(
    "kind,config",
    [
        ("ijepa", tiny_ijepa()),
        (
            "dinov2",
            Dinov2Config(
                hidden_size=32,
                num_hidden_layers=6,
                num_attention_heads=2,
                intermediate_size=64,
                image_size=32,
                patch_size=8,
            ),
        ),
    ],
)
def test_vision_encoders_pool_the_fourth_from_last_block(kind, config):
    enc = HFVisionEncoder(kind, config=config, image_size=32)
    frames = torch.rand(3, 3, 96, 96)
    z = enc({"observation.image": frames})
    assert z.shape == (3, 64)
    x = torch.nn.functional.interpolate(frames, size=(32, 32), mode="bilinear", align_corners=False)
    x = (x - enc.pixel_mean) / enc.pixel_std
    hidden = enc.backbone(pixel_values=x, output_hidden_states=True).hidden_states[-4]
    patches = hidden[:, 1:] if kind == "dinov2" else hidden
    assert_close(z, torch.cat([patches.mean(1), patches.std(1, unbiased=False)], -1))
    assert enc.training is False and not any(p.requires_grad for p in enc.parameters())
    enc.train()
    assert enc.training is False  # stays frozen


def test_missing_weights_offline_say_how_to_pass_a_local_path():
    with pytest.raises(RuntimeError, match="--encoder.name_or_path"):
        HFVisionEncoder("ijepa", name_or_path="facebook/ijepa_vith14_1k")


def test_fingerprint_changes_with_weights():
    torch.manual_seed(0)
    a = HFVisionEncoder("ijepa", config=tiny_ijepa(), image_size=32)
    torch.manual_seed(1)
    b = HFVisionEncoder("ijepa", config=tiny_ijepa(), image_size=32)
    torch.manual_seed(0)
    same = HFVisionEncoder("ijepa", config=tiny_ijepa(), image_size=32)
    assert a.fingerprint()["weights_sha256"] != b.fingerprint()["weights_sha256"]
    assert a.fingerprint() == same.fingerprint()  # the same weights hash alike in another object
    with torch.no_grad():
        next(same.backbone.parameters()).view(-1)[0] += 1e-3
    same._weights_hash = None
    assert same.fingerprint()["weights_sha256"] != a.fingerprint()["weights_sha256"]


def test_cache_reuse_refusal_and_corruption(tiny_dataset, tmp_path):
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    enc = KeypointEncoder()
    cache, hit = encode_dataset(ds, enc, tmp_path)
    assert not hit and cache.latents.shape == (ds.num_frames, 18)
    again, hit = encode_dataset(ds, enc, tmp_path)
    assert hit
    assert_close(again.latents, cache.latents)
    # a different fingerprint is refused, never mixed
    other = {**cache.fingerprint, "encoder": {**cache.fingerprint["encoder"], "scale": 1.0}}
    with pytest.raises(CacheMismatchError, match="scale"):
        load_cache(cache.path, other)
    # truncation is detected by the checksum and the cache is rebuilt
    expected = cache.latents
    path = cache.path / "latents.npy"
    path.write_bytes(path.read_bytes()[:100])
    rebuilt, hit = encode_dataset(ds, enc, tmp_path)
    assert not hit
    assert_close(rebuilt.latents, expected)
    # a build that died before its meta.json is an unfinished cache, rebuilt on the next call
    (cache.path / "meta.json").unlink()
    _, hit = encode_dataset(ds, enc, tmp_path)
    assert not hit


def test_vision_cache_matches_direct_encoding(tiny_dataset, tmp_path):
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    enc = HFVisionEncoder("ijepa", config=tiny_ijepa(), image_size=32)
    cache, _ = encode_dataset(ds, enc, tmp_path, batch_size=200)
    direct = enc({"observation.image": torch.stack([ds[i]["observation.image"] for i in (0, 5)])})
    assert_close(cache.latents[[0, 5]], direct, rtol=1e-4, atol=1e-5)
    assert json.loads((cache.path / "meta.json").read_text())["fingerprint"] == cache_fingerprint(ds, enc)


def _build_in_process(args):
    root, fp, value = args
    calls = []

    def build():
        calls.append(1)
        return np.full((50, 4), value, np.float32), {
            "episode_index": np.zeros(50, np.int64),
            "frame_index": np.arange(50),
            "episode_last": np.full(50, 49),
        }

    cache, hit = get_or_build(root, fp, build)
    return hit, float(cache.latents.mean())


@pytest.mark.slow
def test_two_processes_building_one_cache_do_not_corrupt_it(tmp_path):
    fp = {"dataset": "x", "encoder": "y"}
    with mp.get_context("spawn").Pool(2) as pool:
        results = pool.map(_build_in_process, [(str(tmp_path), fp, 1.0), (str(tmp_path), fp, 1.0)])
    assert sorted(h for h, _ in results) == [False, True]  # the lock lets exactly one build
    assert all(v == 1.0 for _, v in results)


def test_file_backed_cache_gives_the_in_memory_batches(tmp_path):
    """Rows read from the file on demand equal the in-memory array's, so batches are identical."""
    from lerobot_orbit.latents.cache import FileRows, write_cache

    rng = np.random.default_rng(0)
    latents = rng.normal(size=(3000, 40)).astype(np.float32)
    frames = {
        "episode_index": np.zeros(3000, np.int64),
        "frame_index": np.arange(3000),
        "episode_last": np.full(3000, 2999),
    }
    chunks = (latents[i : i + 700] for i in range(0, 3000, 700))  # streamed, as an encoder's batches
    write_cache(tmp_path / "c", {"k": 1}, chunks, frames)
    cache = load_cache(tmp_path / "c")
    assert isinstance(cache.store, FileRows)
    memory = LatentCache.in_memory(torch.from_numpy(latents), *(torch.from_numpy(frames[k]) for k in frames))
    for _ in range(20):
        index = torch.from_numpy(rng.integers(0, 3000, 256))
        assert torch.equal(cache.rows(index), memory.rows(index))
    assert torch.equal(cache.latents, torch.from_numpy(latents))
    assert_close(cache.mean, memory.mean)
    assert_close(cache.std, memory.std)
    # float16 storage: half the bytes, rows read back as float32 of the rounded values
    write_cache(tmp_path / "h", {"k": 1}, latents, frames, dtype="float16")
    half = load_cache(tmp_path / "h")
    assert (tmp_path / "h" / "latents.npy").stat().st_size < 0.51 * (
        tmp_path / "c" / "latents.npy"
    ).stat().st_size
    assert torch.equal(
        half.rows(torch.arange(5)), torch.from_numpy(latents[:5].astype(np.float16).astype(np.float32))
    )
    with pytest.raises(ValueError, match="dtype"):
        write_cache(tmp_path / "b", {"k": 1}, latents, frames, dtype="int8")
