"""The optional extra ``deep`` (JAX, gymnax, rejax, flax): its check and JAX's set-up.

`require_deep` imports the four packages and raises `DeepUnavailableError` (an ImportError)
whose message is one line naming the first one missing (`DEEP_EXTRA_HINT`).

`configure_jax` points JAX's persistent compilation cache at a folder, so that a second process
loads the compiled environment and learners from disk instead of compiling them again:

- the folder is the environment variable ``UAVQIRL_JAX_CACHE``, by default
  ``~/.cache/uavqirl/jax`` (`DEFAULT_CACHE`); ``UAVQIRL_JAX_CACHE=""`` leaves JAX's own
  setting alone, and so does a cache folder already set in JAX's configuration (by
  ``JAX_COMPILATION_CACHE_DIR`` or ``jax.config.update``) where ``UAVQIRL_JAX_CACHE`` is unset;
- programs that take longer than `MIN_COMPILE_S` seconds to compile are kept
  (``jax_persistent_cache_min_compile_time_secs``; JAX's default is 1 s), unless
  ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`` says otherwise.

Where JAX is not imported yet it sets JAX's environment variables
(``JAX_COMPILATION_CACHE_DIR``, ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS``) before importing
it, and in every case ``jax.config.update`` the two options; JAX opens its cache at the first
compilation, so a call after that changes nothing for the process. Both calls are idempotent.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

__all__ = ["CACHE_ENV", "DEEP_EXTRA_HINT", "DEEP_MODULES", "DEFAULT_CACHE", "MIN_COMPILE_S",
           "DeepUnavailableError", "cache_dir", "configure_jax", "quiet_jax", "require_deep"]

DEEP_EXTRA_HINT = "the deep learners need the optional extra: pip install 'uavqirl[deep]'"
"""The start of `DeepUnavailableError`'s message (the missing module follows)."""
DEEP_MODULES = ("jax", "gymnax", "rejax", "flax")
"""The packages of the extra, in the order `require_deep` imports them."""
CACHE_ENV = "UAVQIRL_JAX_CACHE"
"""The environment variable naming JAX's persistent compilation cache folder."""
DEFAULT_CACHE = Path("~/.cache/uavqirl/jax")
"""The cache folder where `CACHE_ENV` is unset (``~`` expanded)."""
MIN_COMPILE_S = 0.5
"""Programs compiled in more seconds than this go to the persistent cache."""


class DeepUnavailableError(ImportError):
    """The optional extra ``deep`` is not installed (one line: `DEEP_EXTRA_HINT` and the module)."""


@contextlib.contextmanager
def quiet_jax() -> Iterator[None]:
    """Hide the pinned libraries' own warnings while tracing.

    rejax 0.1.3's replay buffer asks for int64 actions, which JAX truncates to int32 without
    ``jax_enable_x64``, as meant.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Explicitly requested dtype",
                                category=UserWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        yield


def require_deep() -> None:
    """Import the extra's packages (`DEEP_MODULES`); raise `DeepUnavailableError` if one fails.

    JAX is configured first (`configure_jax`), so that its cache settings precede its import.
    The deprecation warnings their imports raise (rejax's distrax imports TensorFlow
    Probability's JAX substrate, which reads deprecated JAX names) are not shown: they are the
    pinned libraries' business, not the user's.
    """
    configure_jax()
    for name in DEEP_MODULES:
        try:
            with warnings.catch_warnings():  # the extra's own imports warn of JAX's deprecations
                warnings.simplefilter("ignore", DeprecationWarning)
                importlib.import_module(name)
        except ImportError as exc:
            raise DeepUnavailableError(f"{DEEP_EXTRA_HINT} (missing: {name})") from exc


def cache_dir() -> Path | None:
    """The cache folder `configure_jax` sets (None: it leaves JAX's setting alone)."""
    value = os.environ.get(CACHE_ENV)
    if value == "":
        return None
    return Path(value if value is not None else DEFAULT_CACHE).expanduser()


def configure_jax() -> None:
    """Point JAX's persistent compilation cache at `cache_dir` (the module docstring).

    Does nothing where JAX is not installed (`require_deep` reports that).
    """
    folder = cache_dir()
    if folder is None:
        return
    explicit = CACHE_ENV in os.environ
    own_min = "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" in os.environ  # the user's, if set
    if "jax" not in sys.modules:
        if not explicit and os.environ.get("JAX_COMPILATION_CACHE_DIR"):
            return  # the user's own JAX setting
        os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", str(MIN_COMPILE_S))
    try:
        import jax
    except ImportError:
        return
    current = jax.config.jax_compilation_cache_dir  # type: ignore[attr-defined]
    if not explicit and current and current != str(folder):
        return  # set by the user before us
    jax.config.update("jax_compilation_cache_dir", str(folder))
    if not own_min or os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] == str(
            MIN_COMPILE_S):
        jax.config.update(
            "jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
