"""The task registry: named pure task functions, the jobs a sweep spec can name besides ``module:function``."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["TASKS"]

#: name -> pure task function ``fn(*, seed, **params) -> flat dict of numbers``, given as the function
#: or as ``"module:function"`` (imported on first use, so importing this module stays cheap). The
#: trial functions live in :mod:`calgraph.estimation.batch.trials` (and :mod:`calgraph.estimation.handeye.trials`).
TASKS: dict[str, Callable[..., Mapping[str, Any]] | str] = {
    "linear_fit": "calgraph.estimation.batch.trials:linear_fit_trial",
    "handeye_trial": "calgraph.estimation.handeye.trials:handeye_trial",
}
