"""Writing a LeRobot dataset atomically: nothing appears at `root` until the collection is complete.

Both collectors (PushT, ALOHA) write through `atomic_dataset`; only their episode loops differ.
"""

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_orbit.core.io import replace_dir

# LeRobot appends each episode's video to the current mp4 by remuxing the whole file, packet by
# packet, so a collection's cost per episode grows with the frames already in that file: PushT at
# 96 px went from 1.65 to 3.9 s an episode over 1,000 episodes at the 200 MB default (still 2.4 ->
# 3.4 s by episode 230 at 20 MB, as small frames pack many into a megabyte). A 4 MB bound (about
# 80 PushT episodes a file) keeps the remux short; readers follow each episode's file index, so
# nothing downstream sees a difference.
VIDEO_FILE_MB = 4


@contextlib.contextmanager
def atomic_dataset(
    repo_id: str, root: Path, fps: int, features: dict, robot_type: str, use_videos: bool, overwrite: bool
) -> Iterator[LeRobotDataset]:
    """A new `LeRobotDataset` written in `<root>.partial`, finalised and moved to `root` when the
    block ends without error (an interrupted run leaves only the partial folder, cleared by the
    next run). Refuses an existing `root` unless `overwrite`."""
    root = Path(root)
    if root.exists() and not overwrite:
        raise FileExistsError(f"{root} already exists; pass --overwrite=true to replace it.")
    partial = root.with_name(root.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)  # leftovers of an interrupted run
    has_camera = any(f["dtype"] in ("image", "video") for f in features.values())
    ds = LeRobotDataset.create(
        repo_id,
        fps=fps,
        features=features,
        root=partial,
        use_videos=use_videos and has_camera,
        robot_type=robot_type,
        video_backend="pyav",
        video_files_size_in_mb=VIDEO_FILE_MB,
    )
    save_episode = ds.save_episode

    def save_keeping_scheduling(*args, **kwargs):
        with own_scheduling():
            return save_episode(*args, **kwargs)

    ds.save_episode = save_keeping_scheduling
    with no_image_embedding(enabled=not has_camera):
        yield ds
        with own_scheduling():
            ds.finalize()
    replace_dir(partial, root)


@contextlib.contextmanager
def own_scheduling() -> Iterator[None]:
    """Give the calling thread its scheduling policy back after the block.

    The SVT-AV1 encoder behind LeRobot's default video codec (`libsvtav1`, through PyAV) switches
    the thread that encodes to SCHED_FIFO at priority 99 when it runs as root, and leaves it there.
    Every thread and process started from that thread afterwards inherits the policy: torch's
    OpenMP pool, wandb's service process. Where the kernel lets real-time threads take the whole
    CPU (`/proc/sys/kernel/sched_rt_runtime_us` equal to its period), a real-time thread that spins
    keeps ordinary threads off its core for as long as it spins; a collection with frames made the
    rest of `make demo` run that way (docs/log/2026-12-25-demo-stall.md).
    """
    if not hasattr(os, "sched_getscheduler"):  # not Linux
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        if (os.sched_getscheduler(0), os.sched_getparam(0)) != (policy, param):
            os.sched_setscheduler(0, policy, param)


@contextlib.contextmanager
def no_image_embedding(enabled: bool):
    """Skip LeRobot's per-row image embedding while writing a dataset that holds no image.

    `save_episode` runs `embed_images` (a row-by-row `datasets.map`) whatever the features are;
    with no image feature it has nothing to embed and is over half of a state-only collection.
    """
    from lerobot.datasets import dataset_writer

    original = dataset_writer.embed_images
    if enabled:
        dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = original
