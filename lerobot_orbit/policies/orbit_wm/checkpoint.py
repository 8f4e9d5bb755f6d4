"""Reading an orbit_wm checkpoint folder: its `config.json` decoded as LeRobot decodes it, then
its weights loaded strictly, or one error naming the file."""

import contextlib
import io
import json
import tempfile
from pathlib import Path

import draccus
from lerobot.policies.factory import get_policy_class
from lerobot.policies.pretrained import PreTrainedPolicy

from lerobot_orbit.core.errors import DamagedInputError, OrbitInputError, first_line
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig

REEXPORT = (
    "The checkpoint is damaged or from another model: point the flag at a checkpoint folder a "
    "training run saved (<output_dir>/checkpoints/last/pretrained_model), or train again."
)


def decode_config(raw: dict) -> OrbitWMConfig:
    """An orbit_wm `config.json` dict as an `OrbitWMConfig`, as LeRobot decodes it (draccus)."""
    body = {k: v for k, v in raw.items() if k != "type"}
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "config.json"
        file.write_text(json.dumps(body))
        with draccus.config_type("json"):
            return draccus.parse(OrbitWMConfig, str(file), args=[])


def load_orbit_checkpoint(path: str | Path, flag: str = "--policy_path") -> PreTrainedPolicy:
    """Load an orbit_wm checkpoint folder in eval mode, or fail with one message naming the file.

    Refuses other policy types, a `config.json` that is not JSON or does not decode into
    `OrbitWMConfig` (a wrong type, an unknown field), and weights that are unreadable or do not
    match the config's shapes and names (loaded strictly: a partial load is never used). The
    policy class is the one LeRobot's registry names for `orbit_wm` (`OrbitWMPolicy`).
    """
    path = Path(path)
    config_file = path / "config.json"
    if not config_file.is_file():
        raise FileNotFoundError(f"no checkpoint at {flag}={path} (missing {config_file}).")
    try:
        raw = json.loads(config_file.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise DamagedInputError(config_file, f"is not valid JSON ({first_line(e)})", REEXPORT) from e
    policy_type = raw.get("type") if isinstance(raw, dict) else None
    if policy_type != "orbit_wm":
        raise OrbitInputError(
            f"{flag}={path} is a {policy_type!r} policy; this tool needs an orbit_wm world model "
            "(train one with lerobot-orbit-train)."
        )
    try:
        config = decode_config(raw)
    except (draccus.utils.DecodingError, draccus.utils.ParsingError, TypeError, ValueError, KeyError) as e:
        raise DamagedInputError(
            config_file, f"does not decode as an orbit_wm config ({first_line(e)})", REEXPORT
        ) from e
    weights = path / "model.safetensors"
    if not weights.is_file():
        raise FileNotFoundError(f"no weights at {flag}={path} (missing {weights}).")
    try:
        # LeRobot prints "Loading weights from local directory" on every load; a CLI's console is
        # its stage, its bar and its table.
        with contextlib.redirect_stdout(io.StringIO()):
            policy = get_policy_class("orbit_wm").from_pretrained(str(path), config=config, strict=True)
        return policy.eval()
    except OrbitInputError:
        raise
    except Exception as e:  # safetensors header errors, size mismatches, missing or unexpected keys
        raise DamagedInputError(
            weights, f"does not hold this config's weights ({first_line(e)})", REEXPORT
        ) from e
