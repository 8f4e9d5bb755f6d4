"""The import graph: the generic layers reach an environment only by name, through the adapter
registry (`lerobot_orbit.core.adapters`), and the environments never reach into the audit."""

import ast
from pathlib import Path

from conftest import REPO

PACKAGE = REPO / "lerobot_orbit"
GENERIC = ("core", "datasets", "models", "planning", "policies", "latents")
# Imports of PushT modules still left in a generic layer: the PushT keypoint and camera encoders
# (`latents/encoders.py`). They move behind the adapter with the encoders; nothing may join them.
REMAINING = {
    ("latents.encoders", "envs.pusht.refine"),
    ("latents.encoders", "envs.pusht.register"),
    ("latents.encoders", "envs.pusht.sim"),
}


def imports() -> set[tuple[str, str]]:
    """(module, imported module) for every import of a lerobot_orbit module, deferred or not,
    both without the `lerobot_orbit.` prefix."""
    edges = set()
    for path in PACKAGE.rglob("*.py"):
        module = ".".join(path.relative_to(PACKAGE).with_suffix("").parts).removesuffix(".__init__")
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            ours = [n.removeprefix("lerobot_orbit.") for n in names if n.startswith("lerobot_orbit.")]
            edges |= {(module, n) for n in ours}
    return edges


def layer(module: str) -> str:
    return module.split(".")[0]


def test_the_generic_layers_reach_no_environment_but_by_name():
    edges = imports()
    assert edges, "no imports read"
    to_envs = {(m, d) for m, d in edges if layer(m) in GENERIC and layer(d) == "envs"}
    assert to_envs <= REMAINING, sorted(to_envs - REMAINING)
    assert not {(m, d) for m, d in to_envs if layer(m) in ("core", "planning", "models", "policies")}


def test_no_environment_imports_the_audit():
    bad = sorted((m, d) for m, d in imports() if layer(m) == "envs" and layer(d) == "audit")
    assert not bad, bad


def test_the_registry_loads_a_shipped_adapter_by_name():
    import subprocess
    import sys

    # In a fresh interpreter: asking the registry for `pusht` imports PushT's adapter module, and
    # importing the registry alone imports no environment.
    code = (
        "import sys\n"
        "from lerobot_orbit.core.adapters import env_adapter\n"
        "assert not any(m.startswith('lerobot_orbit.envs') for m in sys.modules), 'an env was imported'\n"
        "a = env_adapter('pusht')\n"
        "assert (a.action_low, a.action_high) == (0.0, 512.0) and a.replay is not None\n"
        "assert 'lerobot_orbit.envs.pusht.adapter' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(REPO))
