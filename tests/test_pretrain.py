"""The pixel encoder the project trains itself: the objective's pieces, the probe, and the
pretraining command end to end on a tiny generated dataset (its folder loads through
`make_encoder` like a hub encoder, its fingerprint follows its weights, a stale cache is refused)."""

import json
import shutil

import numpy as np
import pytest
import torch
from conftest import run_cli
from torch.testing import assert_close

from lerobot_orbit.datasets.reading import open_dataset
from lerobot_orbit.latents.cache import CacheMismatchError, load_cache
from lerobot_orbit.latents.encode import encode_dataset
from lerobot_orbit.latents.encoders import EncoderConfig, make_encoder, spatial_softmax
from lerobot_orbit.latents.pretrain import (
    PixelJEPA,
    PretrainSettings,
    cross_correlation,
    draw_anchors,
    patch_mask,
    probe,
    probe_aloha,
    quadratic_features,
    sigreg,
    vicreg,
)


def test_spatial_softmax_finds_a_bright_spot():
    maps = torch.full((1, 1, 5, 9), -30.0)
    maps[0, 0, 4, 0] = 30.0  # bottom-left corner
    assert_close(spatial_softmax(maps), torch.tensor([[-1.0, 1.0]]), atol=1e-4, rtol=0)


def test_anti_collapse_terms_tell_gaussian_from_collapsed():
    torch.manual_seed(0)
    gaussian, collapsed = torch.randn(4096, 16), torch.zeros(4096, 16)
    assert sigreg(gaussian) < 0.01 * sigreg(collapsed)
    assert vicreg(gaussian) < 0.05 and vicreg(collapsed) > 0.98  # the hinge: 1 - sqrt(1e-4)


def test_proprioception_complement_by_hand():
    state = torch.tensor([[1.0, 2.0], [3.0, 5.0]])
    assert_close(
        quadratic_features(state), torch.tensor([[1.0, 2.0, 1.0, 2.0, 4.0], [3.0, 5.0, 9.0, 15.0, 25.0]])
    )
    g = torch.Generator().manual_seed(0)
    s = torch.randn(2000, 2, generator=g)
    copies = torch.cat([s, -s], 1)  # every dim a copy of the state: correlation 1 with one feature
    assert cross_correlation(copies, s) > 0.49
    assert cross_correlation(torch.randn(2000, 4, generator=g), s) < 0.002


def test_complement_feeds_the_state_to_the_predictor():
    settings = PretrainSettings(horizon=2, hidden_sizes=(8, 16), embed_dim=8, proprio_weight=1.0)
    model = PixelJEPA(settings, 2, 32, state_dim=2)
    frames = torch.randint(0, 255, (4, 3, 32, 32), dtype=torch.uint8)
    _, info = model.loss(frames, frames.flip(0), torch.randn(4, 2, 2), 100 * torch.rand(8, 2))
    assert model.predictor[0].in_features == 8 + 2 * 2 + 2 and info["proprio"] >= 0


def test_probe_recovers_a_linear_code_exactly():
    g = torch.Generator().manual_seed(0)
    block, agent = 512 * torch.rand(200, 16, generator=g), 512 * torch.rand(200, 2, generator=g)
    mixing, _ = torch.linalg.qr(torch.randn(18, 18, generator=g))  # well conditioned: ridge ~ exact
    z = torch.cat([block, agent], 1) @ mixing + 3.0
    out = probe(z, block, agent, np.arange(150), np.arange(150, 200))
    assert out["block_r2"] > 0.999 and out["agent_r2"] > 0.999 and out["block_px"] < 1.0
    noise = probe(torch.randn(200, 18, generator=g), block, agent, np.arange(150), np.arange(150, 200))
    assert noise["block_r2"] < 0.2 and noise["block_px"] > 100


def test_aloha_probe_reads_the_cube_in_centimetres():
    g = torch.Generator().manual_seed(0)
    cube, joints = 0.3 * torch.rand(200, 3, generator=g), torch.rand(200, 14, generator=g)
    mixing, _ = torch.linalg.qr(torch.randn(17, 17, generator=g))
    z = torch.cat([cube, joints], 1) @ mixing
    out = probe_aloha(z, cube, joints, np.arange(150), np.arange(150, 200))
    assert out["cube_r2"] > 0.999 and out["cube_cm"] < 0.5 and out["joints_r2"] > 0.999
    blind = probe_aloha(
        torch.cat([joints, torch.randn(200, 3, generator=g)], 1),
        cube,
        joints,
        np.arange(150),
        np.arange(150, 200),
    )
    assert blind["cube_r2"] < 0.2 and blind["cube_cm"] > 5  # joints alone do not say where the cube is
    assert blind["joints_r2"] > 0.999


def test_settings_are_validated():
    with pytest.raises(ValueError, match="--train.objective"):
        PretrainSettings(objective="mae").validate()
    with pytest.raises(ValueError, match="--train.regulariser"):
        PretrainSettings(regulariser="none").validate()
    with pytest.raises(ValueError, match="--train.per_episode"):
        PretrainSettings(batch_size=64, per_episode=5).validate()


def test_anchors_drawn_per_episode_share_their_episode():
    episode = np.repeat(np.arange(10), 30)  # 10 episodes of 30 frames
    rows = np.arange(len(episode))[np.arange(len(episode)) % 30 < 26]  # 26 anchors an episode
    rng = np.random.default_rng(0)
    picked = draw_anchors(rows, episode, 16, 4, rng)
    assert len(np.unique(picked)) == 16 and np.isin(picked, rows).all()
    owners, counts = np.unique(episode[picked], return_counts=True)
    assert len(owners) == 4 and (counts == 4).all()
    # Fewer episodes than groups: the groups there are, then independent draws for the rest.
    picked = draw_anchors(rows[:52], episode, 16, 4, rng)
    assert len(np.unique(picked)) == 16 and set(episode[picked]) == {0, 1}
    # One per episode is the independent draw.
    independent = draw_anchors(rows, episode, 16, 1, np.random.default_rng(3))
    assert (independent == np.random.default_rng(3).choice(rows, 16, replace=False)).all()


def test_loss_backpropagates_into_the_backbone():
    model = PixelJEPA(PretrainSettings(horizon=2, hidden_sizes=(8, 16), embed_dim=8), 2, 32)
    frames = torch.randint(0, 255, (4, 3, 32, 32), dtype=torch.uint8)
    loss, info = model.loss(frames, frames.flip(0), torch.randn(4, 2, 2))
    loss.backward()
    grad = next(model.backbone.parameters()).grad
    assert grad is not None and grad.abs().sum() > 0 and np.isfinite(info["loss"])


def test_contrast_objective_pays_for_telling_frames_apart():
    """Temporal InfoNCE: low when each frame's embedding matches its own future's and no other's."""
    settings = PretrainSettings(objective="contrast", horizon=2, hidden_sizes=(8, 16), embed_dim=8)
    model = PixelJEPA(settings, 2, 32)
    g = torch.Generator().manual_seed(0)
    codes = torch.randn(16, 8, generator=g)
    matched, _ = model.contrast_loss(torch.cat([codes, codes]))
    shuffled, info = model.contrast_loss(torch.cat([codes, codes.roll(1, 0)]))
    assert matched < 0.1 < 2.0 < shuffled and info["accuracy"] == 0.0
    frames = torch.randint(0, 255, (4, 3, 32, 32), dtype=torch.uint8)
    loss, info = model.loss(frames, frames.flip(0), torch.randn(4, 2, 2))
    loss.backward()
    assert next(model.backbone.parameters()).grad.abs().sum() > 0 and 0 <= info["accuracy"] <= 1
    with pytest.raises(ValueError, match="--train.temperature"):
        PretrainSettings(objective="contrast", temperature=0).validate()


def test_patch_mask_hides_the_asked_share_of_cells():
    keep = patch_mask(5, 96, 16, 0.5, None)
    assert keep.shape == (5, 1, 96, 96) and set(keep.unique().tolist()) == {0.0, 1.0}
    cells = keep[:, 0, ::16, ::16]  # one value per 16 px cell
    assert_close(keep, cells.repeat_interleave(16, 1).repeat_interleave(16, 2)[:, None])
    assert (cells == 0).flatten(1).sum(1).tolist() == [18] * 5  # half of the 36 cells, each image
    assert not torch.equal(cells[0], cells[1])  # drawn per image
    edge = patch_mask(2, 20, 16, 0.99, None)  # a partial last cell; never all hidden
    assert edge.shape == (2, 1, 20, 20) and bool((edge.flatten(1).sum(1) > 0).all())


def test_masked_objective_predicts_the_whole_frame_from_a_masked_one():
    """The predictor reads the masked frame's embedding and is scored against the whole frame's
    (gradient stopped); the backbone learns through the masked branch and the anti-collapse term."""
    settings = PretrainSettings(objective="masked", hidden_sizes=(8, 16), embed_dim=8, mask_patch=8)
    model = PixelJEPA(settings, 2, 32)
    assert model.predictor[0].in_features == 8  # no actions, no state
    frames = torch.randint(0, 255, (6, 3, 32, 32), dtype=torch.uint8)
    loss, info = model.loss(frames, frames.flip(0), torch.randn(6, 2, 2))
    assert set(info) == {"loss", "predict", "reg"} and info["predict"] > 0
    loss.backward()
    assert next(model.backbone.parameters()).grad.abs().sum() > 0
    with pytest.raises(ValueError, match="--train.mask_ratio"):
        PretrainSettings(objective="masked", mask_ratio=1.0).validate()


def pretrain(tiny_dataset, out, *extra):
    return run_cli(
        "lerobot-orbit-pretrain",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        f"--output_dir={out}",
        f"--frames_cache_dir={out.parent / 'frames'}",
        "--train.steps=3",
        "--train.batch_size=8",
        "--train.hidden_sizes=[8,16]",
        "--train.embed_dim=8",
        "--wandb.enable=false",
        *extra,
    )


@pytest.mark.slow
def test_pretrain_writes_an_encoder_that_make_encoder_loads(tiny_dataset, tmp_path):
    out = tmp_path / "enc"
    pretrain(tiny_dataset, out)
    settings = json.loads((out / "orbit_encoder.json").read_text())
    assert settings["pooling"] == "spatial_softmax" and settings["image_size"] == 96
    assert set(settings["heldout_episodes"]).isdisjoint(settings["train_episodes"])
    assert settings["probe"]["block_px"] > 0 and settings["probe_random_init"]["block_px"] > 0
    encoder = make_encoder(EncoderConfig(name="resnet", name_or_path=str(out)))
    assert encoder.image_size == 96 and encoder.latent_dim == 32
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    frames = torch.stack([ds[i]["observation.image"] for i in (0, 7)])
    z = encoder({"observation.image": frames})
    assert z.shape == (2, 32) and z.abs().max() <= 1.0  # spatial-softmax coordinates
    with pytest.raises(ValueError, match="--encoder.image_size=64 differs from 96"):
        make_encoder(EncoderConfig(name="resnet", name_or_path=str(out), image_size=64))
    # a second run reads the decoded frames from the cache and refuses to overwrite silently
    proc = run_cli(
        "lerobot-orbit-pretrain", f"--dataset.root={tiny_dataset}", f"--output_dir={out}", check=False
    )
    assert proc.returncode != 0 and "--overwrite=true" in proc.stderr


@pytest.mark.slow
def test_retrained_encoder_gets_a_new_fingerprint_and_the_cache_refuses_it(tiny_dataset, tmp_path):
    out = tmp_path / "enc"
    pretrain(tiny_dataset, out)
    ds = open_dataset("local/pusht_tiny", tiny_dataset)
    first = make_encoder(EncoderConfig(name="resnet", name_or_path=str(out)))
    cache, _ = encode_dataset(ds, first, tmp_path / "cache")
    other = tmp_path / "enc2"
    shutil.copytree(out, other)
    pretrain(tiny_dataset, other, "--overwrite=true", "--seed=1")
    second = make_encoder(EncoderConfig(name="resnet", name_or_path=str(other)))
    assert first.fingerprint()["weights_sha256"] != second.fingerprint()["weights_sha256"]
    with pytest.raises(CacheMismatchError, match="weights_sha256"):
        load_cache(cache.path, {**cache.fingerprint, "encoder": second.fingerprint()})


@pytest.mark.slow
def test_pretraining_continues_from_a_saved_encoder(tiny_dataset, tmp_path):
    first, same, more = tmp_path / "enc", tmp_path / "enc_same", tmp_path / "enc_more"
    pretrain(tiny_dataset, first)
    # no further steps: the continued folder holds exactly the weights it started from
    pretrain(tiny_dataset, same, f"--init_from={first}", "--train.steps=0")
    enc = [make_encoder(EncoderConfig(name="resnet", name_or_path=str(f))) for f in (first, same)]
    assert enc[0].fingerprint()["weights_sha256"] == enc[1].fingerprint()["weights_sha256"]
    pretrain(tiny_dataset, more, f"--init_from={first}", "--train.steps=2")
    saved = json.loads((more / "orbit_encoder.json").read_text())
    assert saved["steps_total"] == 5 and saved["init_from"]["path"] == str(first)
    again = make_encoder(EncoderConfig(name="resnet", name_or_path=str(more)))
    assert again.fingerprint()["weights_sha256"] != enc[0].fingerprint()["weights_sha256"]
    # another split would put the probe's held-out episodes into training: refused
    proc = run_cli(
        "lerobot-orbit-pretrain",
        "--dataset.repo_id=local/pusht_tiny",
        f"--dataset.root={tiny_dataset}",
        f"--output_dir={tmp_path / 'bad'}",
        f"--frames_cache_dir={tmp_path / 'frames'}",
        "--train.hidden_sizes=[8,16]",
        "--train.embed_dim=8",
        "--seed=1",
        f"--init_from={first}",
        check=False,
    )
    assert proc.returncode != 0 and "train episodes" in proc.stderr and not (tmp_path / "bad").exists()


def test_every_encoder_has_a_provenance_note():
    from lerobot_orbit.cli.ablate import ENCODER_NOTES
    from lerobot_orbit.latents.encoders import ENCODERS

    assert set(ENCODERS) <= set(ENCODER_NOTES)


def test_pose_objective_regresses_the_recorded_keypoints():
    settings = PretrainSettings(objective="pose", horizon=2, hidden_sizes=(8, 16), embed_dim=8)
    model = PixelJEPA(settings, 2, 32)
    frames = torch.randint(0, 255, (4, 3, 32, 32), dtype=torch.uint8)
    keypoints = 256 + 100 * torch.randn(4, 16)
    loss, info = model.loss(frames, frames.flip(0), torch.randn(4, 2, 2), keypoints=keypoints)
    loss.backward()
    assert next(model.backbone.parameters()).grad.abs().sum() > 0
    assert info["keypoint_px"] > 0
    # the loss is the head's error on these targets, not on any others
    far, _ = model.loss(frames, frames, torch.randn(4, 2, 2), keypoints=keypoints + 1000)
    assert far > loss
    with pytest.raises(ValueError, match="has none"):
        model.loss(frames, frames, torch.randn(4, 2, 2))


def test_state_only_pusht_dataset_has_its_frames_drawn_from_its_states(tmp_path):
    from lerobot_orbit.envs.pusht.collect import collect
    from lerobot_orbit.latents.pretrain import load_frame_data

    collect("local/imgs", tmp_path / "imgs", 2, seed=5, min_steps=30, max_steps=30, use_videos=False)
    collect("local/bare", tmp_path / "bare", 2, seed=5, min_steps=30, max_steps=30, frames=False)
    recorded = load_frame_data(open_dataset("local/imgs", tmp_path / "imgs"), "observation.image")
    drawn = load_frame_data(
        open_dataset("local/bare", tmp_path / "bare"), "observation.image", tmp_path / "c"
    )
    assert drawn.frames.shape == recorded.frames.shape == (60, 3, 96, 96)
    assert_close(drawn.env_state, recorded.env_state)  # the same episodes
    differing = (drawn.frames.int() - recorded.frames.int()).abs().amax(1).gt(0).sum((1, 2))
    assert differing.max() <= 8, differing  # edge pixels of float32-rounded poses at most
    again = load_frame_data(
        open_dataset("local/bare", tmp_path / "bare"), "observation.image", tmp_path / "c"
    )
    assert torch.equal(torch.as_tensor(np.asarray(again.frames)), drawn.frames)  # from the cache


@pytest.mark.slow
def test_pose_encoder_trains_on_a_state_only_dataset_and_loads_as_keypoints(tmp_path):
    from lerobot_orbit.envs.pusht.collect import collect
    from lerobot_orbit.envs.pusht.render import render_rows
    from lerobot_orbit.latents.encoders import KeypointEncoder

    root = tmp_path / "bare"
    collect("local/bare", root, 4, seed=2, min_steps=40, max_steps=40, frames=False)
    out = tmp_path / "pose"
    run_cli(
        "lerobot-orbit-pretrain",
        "--dataset.repo_id=local/bare",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        f"--frames_cache_dir={tmp_path / 'frames'}",
        "--train.objective=pose",
        "--train.steps=40",
        "--train.batch_size=16",
        "--train.hidden_sizes=[8,16]",
        "--wandb.enable=false",
    )
    saved = json.loads((out / "orbit_encoder.json").read_text())
    assert saved["frames"] == "drawn from the recorded states" and "supervised" in saved["encoder"]
    history = json.loads((out / "history.json").read_text())
    assert history[-1]["keypoint_px"] < history[0]["keypoint_px"]  # it learns to read the block
    headless = tmp_path / "headless"
    shutil.copytree(out, headless)
    (headless / "pretrain_heads.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match="--train.objective=pose"):
        make_encoder(EncoderConfig(name="pose", name_or_path=str(headless)))
    encoder = make_encoder(EncoderConfig(name="pose", name_or_path=str(out)))
    assert isinstance(encoder, KeypointEncoder) and encoder.latent_dim == 18
    assert encoder.input_keys == ("observation.image", "observation.state")
    ds = open_dataset("local/bare", root)
    cols = {k: ds.hf_dataset[k][:5] for k in ("observation.state", "observation.environment_state")}
    agent = torch.stack(cols["observation.state"]).numpy()
    frames = torch.from_numpy(render_rows(agent, torch.stack(cols["observation.environment_state"]).numpy()))
    z = encoder(
        {
            "observation.image": frames.permute(0, 3, 1, 2) / 255.0,
            "observation.state": torch.from_numpy(agent),
        }
    )
    assert_close(encoder.agent_of(z), torch.from_numpy(agent))  # the agent comes from the robot state
    assert encoder.fingerprint()["encoder"] == "pose" and len(encoder.fingerprint()["head_sha256"]) == 64
    # the latent cache of the state-only dataset: its frames drawn, batch by batch
    cache, _ = encode_dataset(ds, encoder, tmp_path / "cache", batch_size=32)
    latents = cache.latents
    assert latents.shape == (ds.num_frames, 18)
    assert_close(latents[:5], z)  # the frames drawn for the cache are the ones drawn above
