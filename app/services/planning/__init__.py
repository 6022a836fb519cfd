"""Planning a study before running it: a model of a fallible human fitted from stored sessions,
simulations with that human, and the power of the analysis page's test by simulation.

Modules: ``model`` (the versioned JSON file of a human model: schema, load and validation, the
hand-written "mistakes m" model), ``fit`` (estimating a model from a study's sessions), ``pool``
(simulating the trials a plan resamples, with the model's human), ``power`` (virtual studies
resampled from the pools: power with its interval per size and comparison, the smallest size
reaching a target, the expected minutes per participant), ``plan`` (a plan end to end) and
``jobs`` (plans started from the dashboard: the form's fields parsed, the runner that runs a plan
in a child process and keeps its progress and result in the database).

It may import ``app.core`` (the fallible human, the randomness module), ``app.db`` (the sessions'
rows) and the other services it builds on (simulation backends, the analysis's statistics, the
plots); it knows no HTTP. It exports the model's names below; the CLI (``app.cli.planning``) also
imports ``plan``, and the dashboard (``app.web.planning``) ``jobs``.
"""

from __future__ import annotations

from app.services.planning.model import (
    MODEL_FORMAT,
    MODEL_VERSION,
    HumanModel,
    KindModel,
    ModelError,
    RateEstimate,
    ResponseTimes,
    load_model,
    mistakes_model,
    save_model,
)

__all__ = [
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "HumanModel",
    "KindModel",
    "ModelError",
    "RateEstimate",
    "ResponseTimes",
    "load_model",
    "mistakes_model",
    "save_model",
]
