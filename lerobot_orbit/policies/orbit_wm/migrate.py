"""Rewrite orbit_wm checkpoints saved with an older config layout: before the encoder and
predictor groups, with options since removed, or with TD-MPC's orbit fields (`rel_anchor`,
`counterfactual`, `counterfactual_weight`, which moved to `TDMPCOrbitConfig`).

    python -m lerobot_orbit.policies.orbit_wm.migrate CHECKPOINT [CHECKPOINT ...]

Project tools read such checkpoints as they are; stock LeRobot CLIs (`--policy.path=`) need
the new layout. Each `config.json` (and a `train_config.json` beside it) is rewritten
atomically; the original is kept as `config.legacy.json` (`train_config.legacy.json`). A
checkpoint already in the new layout is left untouched.
"""

import json
import shutil
import sys
from pathlib import Path

from lerobot_orbit.core.io import atomic_write_json
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import migrate_legacy


def migrate_file(path: Path, policy_key: str | None = None) -> bool:
    """Migrate one JSON file in place (the policy section under `policy_key`); True if changed."""
    raw = json.loads(path.read_text())
    section = raw.get(policy_key) if policy_key else raw
    if not isinstance(section, dict) or section.get("type") != "orbit_wm":
        return False
    new = migrate_legacy(section)
    if new == section:
        return False
    out = {**raw, policy_key: new} if policy_key else new
    shutil.copy2(path, path.with_name(path.stem + ".legacy.json"))
    atomic_write_json(path, out, indent=4, sort_keys=False)
    return True


def migrate_checkpoint(folder: Path) -> list[str]:
    folder = Path(folder)
    if not (folder / "config.json").is_file():
        raise FileNotFoundError(f"{folder}: no config.json (pass a checkpoint folder).")
    changed = []
    if migrate_file(folder / "config.json"):
        changed.append("config.json")
    if (folder / "train_config.json").is_file() and migrate_file(folder / "train_config.json", "policy"):
        changed.append("train_config.json")
    return changed


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        raise SystemExit(__doc__)
    for folder in args:
        changed = migrate_checkpoint(Path(folder))
        print(f"{folder}: {'migrated ' + ', '.join(changed) if changed else 'already current'}")


if __name__ == "__main__":
    main()
