"""`make bench`: speed and memory figures on this machine, each against a baseline of the same run.

Prints JSON and a markdown table and writes both to --out. Nothing here asserts a time: the
figures are for reading (targets are in the README's performance section).

Data: the training-grid and planning figures depend only on tensor shapes, so they run on
synthetic pairs shaped like PushT's (D = 18 latent, 16 x 2 windows, 1200 + 384 pairs). Encoding,
closed loop and memory use a small dataset the collector writes under --out.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lerobot_orbit.core.loss import PAPER_LAMBDA
from lerobot_orbit.core.views import VIEWS

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.render import bench_render  # noqa: E402  (a script beside this one)


def timeit(fn, repeat: int = 5, warmup: int = 1) -> float:
    """Median seconds of `fn()` over `repeat` runs after `warmup` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def synthetic_pairs(n: int, seed: int = 0):
    from lerobot_orbit.audit.protocol import Pairs

    g = torch.Generator().manual_seed(seed)
    state = torch.rand(n, 2, generator=g) * 512
    windows = state[:, None] + torch.randn(n, 16, 2, generator=g) * 60
    return Pairs(
        torch.randn(n, 18, generator=g),
        torch.randn(n, 18, generator=g),
        windows,
        state,
        np.repeat(np.arange(n // 100 + 1), 100)[:n],
        np.arange(n),
    )


def bench_encoding(root: Path) -> dict:
    from transformers import IJepaConfig

    from lerobot_orbit.datasets.reading import iter_frames, open_dataset
    from lerobot_orbit.latents.encode import encode_dataset
    from lerobot_orbit.latents.encoders import HFVisionEncoder, KeypointEncoder

    ds = open_dataset("local/bench", root)
    out = {}
    kp = KeypointEncoder()
    frames = next(iter_frames(ds, kp.input_keys, batch_size=ds.num_frames))
    with torch.no_grad():
        batched = timeit(lambda: kp(frames))
        loop = timeit(
            lambda: [kp({k: v[i : i + 1] for k, v in frames.items()}) for i in range(ds.num_frames)], repeat=3
        )
    out["keypoints"] = {
        "frames": ds.num_frames,
        "batched_fps": ds.num_frames / batched,
        "per_frame_fps": ds.num_frames / loop,
        "speedup": loop / batched,
    }
    vit = HFVisionEncoder(
        "ijepa",
        config=IJepaConfig(
            hidden_size=64,
            num_hidden_layers=6,
            num_attention_heads=4,
            intermediate_size=128,
            image_size=64,
            patch_size=8,
        ),
        image_size=64,
    )
    images = torch.rand(256, 3, 96, 96)
    with torch.no_grad():
        batched = timeit(lambda: vit({"observation.image": images}), repeat=3)
        loop = timeit(lambda: [vit({"observation.image": images[i : i + 1]}) for i in range(256)], repeat=2)
    out["tiny_vit_64px"] = {
        "frames": 256,
        "batched_fps": 256 / batched,
        "per_frame_fps": 256 / loop,
        "speedup": loop / batched,
    }
    out["pixel_encoder"] = bench_pixel_encoder(out["keypoints"]["batched_fps"])
    cache_root = root.parent / "bench_cache"
    start = time.perf_counter()
    encode_dataset(ds, vit, cache_root, batch_size=128)  # build (frames decoded from the dataset)
    build = time.perf_counter() - start
    hit = timeit(lambda: encode_dataset(ds, vit, cache_root), repeat=3, warmup=0)
    out["cache"] = {
        "build_s": build,
        "hit_s": hit,
        "speedup": build / hit,
        "frames": ds.num_frames,
        "build_fps_with_decode": ds.num_frames / build,
    }
    return out


def bench_pixel_encoder(keypoint_fps: float) -> dict:
    """The encoder lerobot-orbit-pretrain trains (a small ResNet with a spatial softmax, 96 px):
    frames/s of pretraining (the JEPA step, two frames a sample) and of frozen encoding."""
    from lerobot_orbit.latents.encoders import pool_feature_map
    from lerobot_orbit.latents.pretrain import PixelJEPA, PretrainSettings, to_pixels

    settings = PretrainSettings()
    model = PixelJEPA(settings, action_dim=2, image_size=96)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    frames = torch.randint(0, 255, (settings.batch_size, 3, 96, 96), dtype=torch.uint8)
    actions = torch.randn(settings.batch_size, settings.horizon, 2)

    def step():
        loss, _ = model.loss(frames, frames.flip(0), actions)
        opt.zero_grad()
        loss.backward()
        opt.step()

    train_s = timeit(step, repeat=5)
    images = torch.randint(0, 255, (256, 3, 96, 96), dtype=torch.uint8)
    model.eval()
    with torch.no_grad():
        encode_s = timeit(
            lambda: pool_feature_map(
                model.backbone(pixel_values=to_pixels(images, 96)).last_hidden_state, "spatial_softmax"
            ),
            repeat=3,
        )
    return {
        "pretrain_fps": 2 * settings.batch_size / train_s,
        "encode_fps": 256 / encode_s,
        "keypoint_fps": keypoint_fps,
        "encode_vs_keypoints": (256 / encode_s) / keypoint_fps,
    }


def bench_training() -> dict:
    from lerobot_orbit.audit.experiments import HEADLINE_MODELS, train_models
    from lerobot_orbit.audit.protocol import TrainSettings, new_predictor
    from lerobot_orbit.core.loss import orbit_consistency_loss
    from lerobot_orbit.core.views import to_view

    pairs = synthetic_pairs(1584)
    train = pairs.take(np.arange(1200))
    model = new_predictor(train, TrainSettings(), 0)
    z, y = model.embed(train.z[:256]), model.embed(train.z_next[:256])
    w = torch.stack([to_view(train.windows[:256], train.state[:256], v) for v in ("abs", "rel")])

    def batched_step():
        loss, _ = orbit_consistency_loss(model.forward_views(z, w, list(VIEWS)), y, PAPER_LAMBDA)
        loss.backward()

    def per_view_step():
        preds = torch.stack([model(z, w[k], v) for k, v in enumerate(("abs", "rel"))])
        loss, _ = orbit_consistency_loss(preds, y, PAPER_LAMBDA)
        loss.backward()

    batched, per_view = timeit(batched_step, repeat=50, warmup=5), timeit(per_view_step, repeat=50, warmup=5)
    start = time.perf_counter()
    for seed in (0, 1, 2):
        train_models(train, HEADLINE_MODELS, TrainSettings(), seed)
    grid = time.perf_counter() - start
    share = arithmetic_share(train)
    return {
        "step_batched_ms": 1000 * batched,
        "step_per_view_ms": 1000 * per_view,
        "speedup": per_view / batched,
        "grid_6x3_800_steps_s": grid,
        "grid_target_s": 35,
        # The share of a grid cell's time in its matrix products and GELU (forward and backward),
        # from a profile of one lambda_16 cell in this run; times the grid, what those kernels cost.
        "grid_arithmetic_share": share,
        "grid_arithmetic_s": share * grid,
    }


ARITHMETIC_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::gelu", "aten::gelu_backward")


def arithmetic_share(train) -> float:
    """Profile 100 steps of one grid cell: the matrix products' and GELU's share of its CPU time."""
    from torch.profiler import ProfilerActivity, profile

    from lerobot_orbit.audit.protocol import TrainSettings, train_predictor

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        train_predictor(train, "repaired", PAPER_LAMBDA, TrainSettings(steps=100), 0)
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    return sum(e.self_cpu_time_total for e in events if e.key in ARITHMETIC_OPS) / total


def bench_planning() -> dict:
    from lerobot_orbit.audit.protocol import TrainSettings, new_predictor
    from lerobot_orbit.core.views import to_view
    from lerobot_orbit.planning import PlannerConfig
    from lerobot_orbit.planning.config import SelectConfig
    from lerobot_orbit.planning.planner import plan, score_candidates

    pairs = synthetic_pairs(1200)
    model = new_predictor(pairs, TrainSettings(), 0).eval()
    offsets = torch.tensor([0, 3, 5, 8, 10, 13, 16, 18, 21, 23, 26, 29, 31, 34, 36, 39])
    z, goal = model.embed(pairs.z[0]), model.embed(pairs.z_next[0])
    state = pairs.state[0]
    bank = to_view(pairs.windows[:1024], pairs.state[:1024], "rel")
    cands = to_view(pairs.windows[:32], state.expand(32, -1), "abs")
    out = {}
    with torch.no_grad():
        batched = timeit(lambda: score_candidates(model, z, goal, cands, "abs"), repeat=200, warmup=20)
        loop = timeit(lambda: [score_candidates(model, z, goal, c[None], "abs") for c in cands], repeat=50)
        g = torch.Generator().manual_seed(0)
        decision = timeit(
            lambda: plan(model, z, goal, state, PlannerConfig(), offsets, 2, bank, g), repeat=200, warmup=20
        )
        cem_cfg = PlannerConfig(select=SelectConfig(cem_iterations=10))
        cem = timeit(lambda: plan(model, z, goal, state, cem_cfg, offsets, 2, bank, g), repeat=30, warmup=3)
    out.update(
        {
            "score_32_batched_ms": 1000 * batched,
            "score_32_loop_ms": 1000 * loop,
            "speedup": loop / batched,
            "decision_ms": 1000 * decision,
            "decision_target_ms": 2.0,
            "cem_rounds_per_s": 10 / (cem - decision) if cem > decision else float("inf"),
        }
    )
    return out


def bench_closed_loop(root: Path, out: Path) -> dict:
    from lerobot_orbit.audit.experiments import export_policy
    from lerobot_orbit.audit.protocol import TrainSettings, train_predictor
    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.envs.pusht.closed_loop import PlannerAgent, RandomAgent, fixed_goal_episode
    from lerobot_orbit.envs.pusht.sim import make_env
    from lerobot_orbit.latents.encoders import EncoderConfig
    from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint

    pairs = synthetic_pairs(1200)
    settings = TrainSettings(steps=50)
    predictor = train_predictor(pairs, "repaired", PAPER_LAMBDA, settings, 0)
    ckpt = out / "bench_ckpt"
    export_policy(
        predictor,
        open_dataset("local/bench", root).meta,
        pairs,
        ckpt,
        "repaired",
        PAPER_LAMBDA,
        settings,
        EncoderConfig(name="keypoints"),
    )
    env = make_env("environment_state_agent_pos", max_episode_steps=301)
    steps = 300

    def rate(agent) -> float:
        t = time.perf_counter()
        fixed_goal_episode(agent, env, 0, steps)
        return steps / (time.perf_counter() - t)

    bare = np.median([rate(RandomAgent(0)) for _ in range(3)])
    with torch.no_grad():
        planner = np.median([rate(PlannerAgent(load_orbit_checkpoint(ckpt), "rel")) for _ in range(3)])
    return {
        "env_steps_per_s_planner": float(planner),
        "env_steps_per_s_random": float(bare),
        "ratio": float(planner / bare),
    }


def peak_rss_mb(code: str) -> float:
    """Peak RSS of a fresh Python process running `code`."""
    script = (
        code
        + "\nimport resource, json; print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    return int(proc.stdout.strip().splitlines()[-1]) / 1024


def bench_memory(root: Path, out: Path) -> dict:
    base = "import torch, lerobot_orbit.cli.ablate"
    return {
        "python_torch_lerobot_baseline_mb": peak_rss_mb(base),
        "encode_mb": peak_rss_mb(
            base + f"\nfrom lerobot_orbit.cli.encode import EncodeConfig, DatasetArgs, run\n"
            f"run(EncodeConfig(dataset=DatasetArgs('local/bench', {str(root)!r}), "
            f"cache_dir={str(out / 'mem_cache')!r}))"
        ),
        "train_grid_mb": peak_rss_mb(
            base + "\nimport sys; sys.path.insert(0, 'benchmarks')\nimport run as b\nb.bench_training()"
        ),
        "plan_eval_mb": peak_rss_mb(
            base + "\nimport sys; sys.path.insert(0, 'benchmarks')\nimport run as b\n"
            f"from pathlib import Path\nb.bench_closed_loop(Path({str(root)!r}), "
            f"Path({str(out)!r}))"
        ),
    }


def bench_cache_memory(out: Path, frames: int = 1_000_000, dim: int = 2560, steps: int = 100) -> dict:
    """Peak RSS of training steps on a memory-mapped synthetic cache of `frames` fp16 latents.

    The cache (2 x 1280 floats a frame, as I-JEPA ViT-H mean+std pooling, float16: about 5 GB)
    is streamed to disk in chunks; a fresh process opens it, checks its checksums and trains
    `steps` batches of 256 random anchors (4 rows each: t, t-1, t+Delta, t+Delta-1). Its peak
    RSS is compared with the file size, what loading the cache into memory would take.
    """
    import shutil

    from lerobot_orbit.latents.cache import write_cache

    path = out / "mmap_cache"
    shutil.rmtree(path, ignore_errors=True)
    rng = np.random.default_rng(0)
    block = rng.standard_normal((10_000, dim), dtype=np.float32)
    chunks = (block + np.float32(i / 1000) for i in range(frames // len(block)))
    episode = np.arange(frames) // 200
    table = {"episode_index": episode, "frame_index": np.arange(frames) % 200}
    table["episode_last"] = (episode + 1) * 200 - 1
    start = time.perf_counter()
    write_cache(path, {"synthetic": frames}, chunks, table, dtype="float16")
    write_s = time.perf_counter() - start
    size_mb = (path / "latents.npy").stat().st_size / 2**20
    script = Path(__file__).with_name("cache_train.py")
    proc = subprocess.run(
        [sys.executable, str(script), str(path), str(steps), "256"],
        capture_output=True,
        text=True,
        check=True,
    )
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    shutil.rmtree(path, ignore_errors=True)
    return {
        "frames": frames,
        "latent_dim": dim,
        "cache_file_mb": size_mb,
        "write_s": write_s,
        "train_peak_rss_mb": res["peak_rss_mb"],
        "train_steps_per_s": res["steps_per_s"],
        "rss_target_mb": 3072,
    }


def machine() -> dict:
    cpu = platform.processor()
    try:
        cpu = next(
            line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")
        )
    except (OSError, StopIteration):
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }


def markdown(res: dict) -> str:
    e, t, p, c, m = (res[k] for k in ("encoding", "training", "planning", "closed_loop", "memory"))
    lt = res["lerobot_train"]
    rows = [
        (
            "lerobot-orbit-train step (control preset, batch 256, video dataset) vs its bare step",
            f"{lt['train_steps_per_s']:.0f} steps/s, {lt['train_step_ms']:.1f}/{lt['bare_step_ms']:.1f} ms",
            f"{lt['ratio_to_bare']:.2f}x (target {lt['target_ratio']}x)",
        ),
        (
            "PushT frames drawn from recorded states vs gym-pusht's render, one core",
            f"{res['frames_drawn']['frame_renderer_episodes_per_s']:.1f} episodes/s "
            f"({res['frames_drawn']['frame_renderer_ms']:.2f} ms a frame)",
            f"{res['frames_drawn']['speedup']:.1f}x; "
            f"identical: {res['frames_drawn']['byte_identical_frames']}",
        ),
        (
            "keypoint encoding, batched vs per frame",
            f"{e['keypoints']['batched_fps']:,.0f} frames/s",
            f"{e['keypoints']['speedup']:.0f}x",
        ),
        (
            "tiny ViT encoding, batched vs per frame",
            f"{e['tiny_vit_64px']['batched_fps']:,.0f} frames/s",
            f"{e['tiny_vit_64px']['speedup']:.1f}x",
        ),
        (
            "pixel encoder (lerobot-orbit-pretrain's ResNet, 96 px): pretraining / encoding vs keypoints",
            f"{e['pixel_encoder']['pretrain_fps']:,.0f} / {e['pixel_encoder']['encode_fps']:,.0f} frames/s",
            f"{e['pixel_encoder']['encode_vs_keypoints']:.1e}x",
        ),
        (
            "latent cache hit vs rebuild (incl. decode)",
            f"{e['cache']['hit_s'] * 1000:.0f} ms vs {e['cache']['build_s']:.1f} s",
            f"{e['cache']['speedup']:.0f}x",
        ),
        (
            "Eq. (repair) step, views batched vs one pass per view",
            f"{t['step_batched_ms']:.2f} ms",
            f"{t['speedup']:.2f}x",
        ),
        (
            "paper grid 6 models x 3 seeds, n 1200, 800 steps",
            f"{t['grid_6x3_800_steps_s']:.1f} s, of which matrix products and GELU "
            f"{t['grid_arithmetic_s']:.1f} s",
            f"target {t['grid_target_s']} s",
        ),
        (
            "32-candidate scoring, batched vs loop",
            f"{p['score_32_batched_ms']:.3f} ms",
            f"{p['speedup']:.0f}x",
        ),
        (
            "one planner decision (draw + score + pick)",
            f"{p['decision_ms']:.2f} ms",
            f"target {p['decision_target_ms']} ms",
        ),
        ("CEM rounds per second", f"{p['cem_rounds_per_s']:.0f}", "—"),
        (
            "closed loop env steps/s, planner vs random",
            f"{c['env_steps_per_s_planner']:.0f} steps/s",
            f"{c['ratio']:.2f}x of bare sim",
        ),
        (
            "peak RSS encode / train grid / plan-eval",
            f"{m['encode_mb']:.0f} / {m['train_grid_mb']:.0f} / {m['plan_eval_mb']:.0f} MB",
            f"baseline {m['python_torch_lerobot_baseline_mb']:.0f} MB",
        ),
    ]
    cm = res["cache_memory"]
    rows.append(
        (
            f"training on a disk-read {cm['frames'] / 1e6:.0f}M-frame {cm['latent_dim']}-D fp16 cache",
            f"peak RSS {cm['train_peak_rss_mb']:.0f} MB, {cm['train_steps_per_s']:.0f} steps/s",
            f"file {cm['cache_file_mb'] / 1024:.1f} GB; target < {cm['rss_target_mb'] / 1024:.0f} GB",
        )
    )
    mach = res["machine"]
    head = f"Machine: {mach['cpu']}, {mach['cores']} cores, torch {mach['torch']}\n\n"
    return (
        head
        + "| figure | value | vs baseline |\n|---|---|---|\n"
        + "\n".join(f"| {a} | {b} | {c} |" for a, b, c in rows)
        + "\n"
    )


def bench_lerobot_train(root: Path, out: Path) -> dict:
    """lerobot-orbit-train at batch 256 on a video dataset against the policy's own bare step.

    `benchmarks/train_overhead.py` trains the control preset through LeRobot's loop in a child
    process and times, on the loop's last full batch and in that process before and after: the
    policy's forward, backward and optimizer step (`bare`), and LeRobot's `update_policy`. The
    step is the loop's median wall time from one update's start to the next (data included).
    """
    cmd = [
        sys.executable,
        str(Path(__file__).resolve().parent / "train_overhead.py"),
        f"--out={out / 'bench_train'}",
        f"--data={root}",
        "--steps=400",
        "--one",
        "orbit_wm",
        "256",
    ]
    r = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines()[-1])
    return {
        "bare_step_ms": r["bare_step_ms"],
        "bare_step_before_after_ms": r["bare_step_before_after_ms"],
        "update_ms": r["update_ms"],
        "train_step_ms": r["step_ms"],
        "train_steps_per_s": 1000 / r["step_ms"],
        "ratio_to_bare": r["bare_over_step"],
        "target_ratio": 0.8,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("outputs/bench"))
    args = parser.parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    root = out / "data" / "bench"
    if not (root / "meta" / "info.json").is_file():
        from lerobot_orbit.envs.pusht.collect import collect

        collect("local/bench", root, num_episodes=10, seed=0, use_videos=True, overwrite=True)
    torch.manual_seed(0)
    res = {
        "machine": machine(),
        "encoding": bench_encoding(root),
        "frames_drawn": bench_render(),
        "training": bench_training(),
        "lerobot_train": bench_lerobot_train(root, out),
        "planning": bench_planning(),
        "closed_loop": bench_closed_loop(root, out),
        "memory": bench_memory(root, out),
        "cache_memory": bench_cache_memory(out),
    }
    (out / "bench.json").write_text(json.dumps(res, indent=2))
    (out / "bench.md").write_text(markdown(res))
    print(json.dumps(res, indent=2))
    print(markdown(res))


if __name__ == "__main__":
    main()
