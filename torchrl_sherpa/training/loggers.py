"""Loggers of a run: :mod:`torchrl.record.loggers` under the run directory; W&B never waits on a login."""

from __future__ import annotations

import logging
import os
from typing import Any

__all__ = ["LOGGER_BACKENDS", "make_logger", "wandb_mode"]

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")  #: the choices of ``logger.backend``

log = logging.getLogger(__name__)


def _wandb_has_key() -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:
        import netrc

        path = os.environ.get("NETRC", os.path.expanduser("~/.netrc"))
        if os.path.exists(path):
            hosts = netrc.netrc(path).hosts
            return any("wandb" in h for h in hosts)
    except Exception:  # a malformed netrc is no key
        return False
    return False


def wandb_mode(requested: str | None = None, where: str = "") -> str:
    """The W&B mode to use: ``WANDB_MODE`` (or ``requested``) when it is ``offline`` or
    ``disabled``; otherwise ``online`` when an API key is configured (``WANDB_API_KEY`` or a
    netrc entry), else ``offline`` with a warning (a run never waits on a login prompt).

    Examples:
        >>> wandb_mode("disabled")
        'disabled'
    """
    mode = requested or os.environ.get("WANDB_MODE", "") or "online"
    if mode in ("offline", "disabled", "dryrun"):
        return "offline" if mode == "dryrun" else mode
    if not _wandb_has_key():
        log.warning("W&B: no API key found (set WANDB_API_KEY or run `wandb login`); logging offline%s. "
                    "Upload later with `wandb sync`.", f" to {where}" if where else "")
        return "offline"
    return "online"


def make_logger(
    backend: str,
    run_dir: str,
    exp_name: str,
    project: str = "torchrl_sherpa",
    config: dict[str, Any] | None = None,
    wandb_id: str | None = None,
    wandb_mode: str | None = None,
    init_timeout: float = 20.0,
    group: str | None = None,
    tags: list[str] | None = None,
    job_type: str | None = None,
):
    """A :mod:`torchrl.record.loggers` logger writing under ``run_dir``.

    ``backend``: ``"csv"``, ``"tensorboard"``, ``"wandb"`` or ``"none"``; ``group``, ``tags`` and
    ``job_type`` go to W&B (the others have no such notion). W&B runs in the mode
    :func:`wandb_mode` picks (offline under ``run_dir/wandb`` without a key; sync it later with
    ``wandb sync``). Online, a server that does not answer within ``init_timeout`` seconds (W&B's
    own ``init_timeout``, 90 s by default there) gives a warning and the run logs offline
    instead of failing.
    """
    from torchrl.record.loggers import CSVLogger, TensorboardLogger, WandbLogger

    if backend in (None, "", "none"):
        return None
    if backend == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=run_dir)
    if backend == "tensorboard":
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise ImportError('logger.backend=tensorboard needs the tensorboard package: pip install -e ".[tensorboard]" '
                              "(or use logger.backend=csv or wandb).") from None
        return TensorboardLogger(exp_name=exp_name, log_dir=run_dir)
    if backend == "wandb":
        import wandb

        mode = _wandb_mode(wandb_mode, f"{run_dir}/wandb")
        os.environ.setdefault("WANDB_SILENT", "true")
        kwargs: dict[str, Any] = {"config": config or {}, "resume": "allow", "exp_name": exp_name,
                                  "save_dir": run_dir, "project": project, "id": wandb_id,
                                  "group": group, "tags": list(tags or []), "job_type": job_type}
        if mode != "online":  # the init argument, since W&B reads WANDB_MODE once per process
            return WandbLogger(offline=mode == "offline", mode=mode, **kwargs)
        try:
            return WandbLogger(offline=False, settings=wandb.Settings(init_timeout=float(init_timeout)), **kwargs)
        except Exception as err:  # noqa: BLE001 - W&B raises CommError, UsageError, timeouts...
            log.warning("W&B: the server did not answer (%s: %s); logging offline to %s/wandb. Upload later "
                        "with `wandb sync`.", type(err).__name__, str(err).splitlines()[0] if str(err) else "",
                        run_dir)
            try:
                wandb.finish()
            except Exception:  # noqa: BLE001 - nothing to finish
                pass
            return WandbLogger(offline=True, mode="offline", **kwargs)
    raise ValueError(f"Unknown logger backend {backend!r}: use one of {', '.join(LOGGER_BACKENDS)}.")


_wandb_mode = wandb_mode  # make_logger's argument shadows the function's name
