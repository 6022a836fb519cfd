"""Planning a study before running it: a model of a fallible human fitted from stored sessions,
simulations with that human, and the power of the analysis page's test by simulation.

Modules: ``model`` (the versioned JSON file of a human model: schema, load and validation, the
hand-written "mistakes m" model), ``fit`` (estimating a model from a study's sessions), ``pool``
(simulating the trials a plan resamples, with the model's human), ``power`` (virtual studies
resampled from the pools: power with its interval per size and comparison, the smallest size
reaching a target, the expected minutes per participant), ``plan`` (a plan end to end),
``plan_form`` (the dashboard's planning form: its fields parsed, the human model it names) and
``jobs`` (the runner that runs a dashboard plan in a child process and keeps its progress and
result in the database).

It may import ``app.core`` (the fallible human, the randomness module), ``app.db`` (the sessions'
rows) and the other services it builds on (simulation backends, the analysis's statistics, the
plots); it knows no HTTP. It exports the model's names below; the CLI (``app.cli.planning``) also
imports ``plan``, and the dashboard (``app.web.planning``) ``plan_form`` and ``jobs``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.planning.fit import fit_study as fit_study
    from app.services.planning.fit import study_human_model as study_human_model
    from app.services.planning.jobs import HEARTBEAT_SECONDS as HEARTBEAT_SECONDS
    from app.services.planning.jobs import MAX_RUNNING_PLANS as MAX_RUNNING_PLANS
    from app.services.planning.jobs import PlanNotFound as PlanNotFound
    from app.services.planning.jobs import PlanRunner as PlanRunner
    from app.services.planning.jobs import job_of as job_of
    from app.services.planning.jobs import recent_jobs as recent_jobs
    from app.services.planning.jobs import status_json as status_json
    from app.services.planning.jobs import stop_job as stop_job
    from app.services.planning.model import MODEL_FORMAT as MODEL_FORMAT
    from app.services.planning.model import MODEL_VERSION as MODEL_VERSION
    from app.services.planning.model import HumanModel as HumanModel
    from app.services.planning.model import KindModel as KindModel
    from app.services.planning.model import ModelError as ModelError
    from app.services.planning.model import RateEstimate as RateEstimate
    from app.services.planning.model import ResponseTimes as ResponseTimes
    from app.services.planning.model import load_model as load_model
    from app.services.planning.model import mistakes_model as mistakes_model
    from app.services.planning.model import save_model as save_model
    from app.services.planning.plan import PlanRequest as PlanRequest
    from app.services.planning.plan import PlanResult as PlanResult
    from app.services.planning.plan import run_plan as run_plan
    from app.services.planning.plan_form import MAX_MODEL_BYTES as MAX_MODEL_BYTES
    from app.services.planning.plan_form import MAX_POOL_TRIALS as MAX_POOL_TRIALS
    from app.services.planning.plan_form import MAX_STUDIES as MAX_STUDIES
    from app.services.planning.plan_form import PLAN_ALGORITHMS as PLAN_ALGORITHMS
    from app.services.planning.plan_form import PlanForm as PlanForm
    from app.services.planning.plan_form import PlanFormError as PlanFormError
    from app.services.planning.plan_form import human_model_of as human_model_of
    from app.services.planning.plan_form import parse_plan_form as parse_plan_form
    from app.services.planning.plan_form import study_id_of as study_id_of
    from app.services.planning.pool import PLAN_COUNTERS as PLAN_COUNTERS

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "fit": (
        "fit_study",
        "study_human_model",
    ),
    "jobs": (
        "HEARTBEAT_SECONDS",
        "MAX_RUNNING_PLANS",
        "PlanNotFound",
        "PlanRunner",
        "job_of",
        "recent_jobs",
        "status_json",
        "stop_job",
    ),
    "plan_form": (
        "MAX_MODEL_BYTES",
        "MAX_POOL_TRIALS",
        "MAX_STUDIES",
        "PLAN_ALGORITHMS",
        "PlanForm",
        "PlanFormError",
        "human_model_of",
        "parse_plan_form",
        "study_id_of",
    ),
    "model": (
        "HumanModel",
        "KindModel",
        "MODEL_FORMAT",
        "MODEL_VERSION",
        "ModelError",
        "RateEstimate",
        "ResponseTimes",
        "load_model",
        "mistakes_model",
        "save_model",
    ),
    "plan": (
        "PlanRequest",
        "PlanResult",
        "run_plan",
    ),
    "pool": ("PLAN_COUNTERS",),
}
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "HEARTBEAT_SECONDS",
    "MAX_MODEL_BYTES",
    "MAX_POOL_TRIALS",
    "MAX_RUNNING_PLANS",
    "MAX_STUDIES",
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "PLAN_ALGORITHMS",
    "PLAN_COUNTERS",
    "HumanModel",
    "KindModel",
    "ModelError",
    "PlanForm",
    "PlanFormError",
    "PlanNotFound",
    "PlanRequest",
    "PlanResult",
    "PlanRunner",
    "RateEstimate",
    "ResponseTimes",
    "fit_study",
    "human_model_of",
    "job_of",
    "load_model",
    "mistakes_model",
    "parse_plan_form",
    "recent_jobs",
    "run_plan",
    "save_model",
    "status_json",
    "stop_job",
    "study_human_model",
    "study_id_of",
]
