"""Messages for the hub, which users have and offline machines do not."""

import os


def offline() -> bool:
    """True when the Hugging Face hub is switched off by the usual environment variables."""
    return any(
        os.environ.get(k, "").lower() in ("1", "true", "yes")
        for k in ("HF_HUB_OFFLINE", "HF_DATASETS_OFFLINE")
    )


def hub_error(what: str, repo_id: str, flag: str) -> RuntimeError:
    """A clear error for a hub download that could not happen, naming the flag for a local copy."""
    return RuntimeError(
        f"Could not load the {what} '{repo_id}' from the Hugging Face hub (offline, or the repo is "
        f"unreachable). Pass a local copy instead with {flag}."
    )
