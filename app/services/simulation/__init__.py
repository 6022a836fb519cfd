"""Simulated-human trials: batches in this process or in worker processes (``batches``), on Ray
(``ray_backend``), grids of settings (``sweep``), runs stored in the database with their
progress (``runs``), and the participant bot that plays a session through the HTTP API
(``bot``).

It may import ``app.core``, ``app.db`` and the packages ``planning`` (a human model for the
simulated human) and ``operations``; it knows no HTTP beyond the bot's client. The web and the
CLI use only the names exported here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.simulation.batches import LocalBackend as LocalBackend
    from app.services.simulation.batches import SimulationPlan as SimulationPlan
    from app.services.simulation.batches import TrialBackend as TrialBackend
    from app.services.simulation.bot import BotError as BotError
    from app.services.simulation.bot import play as play_session
    from app.services.simulation.ray_backend import RayBackend as RayBackend
    from app.services.simulation.ray_backend import check_address as check_address
    from app.services.simulation.ray_backend import ray_connection as ray_connection
    from app.services.simulation.runs import DASHBOARD_ALGORITHMS as DASHBOARD_ALGORITHMS
    from app.services.simulation.runs import MAX_DASHBOARD_TRIALS as MAX_DASHBOARD_TRIALS
    from app.services.simulation.runs import MAX_PENDING_DASHBOARD_RUNS as MAX_PENDING_DASHBOARD_RUNS
    from app.services.simulation.runs import SETTINGS as SETTINGS
    from app.services.simulation.runs import DashboardRunner as DashboardRunner
    from app.services.simulation.runs import RunError as RunError
    from app.services.simulation.runs import RunRequest as RunRequest
    from app.services.simulation.runs import get_run as get_run
    from app.services.simulation.runs import parse_dashboard_form as parse_dashboard_form
    from app.services.simulation.runs import progress_json as progress_json
    from app.services.simulation.runs import recent_runs as recent_runs
    from app.services.simulation.runs import run_and_store as run_and_store
    from app.services.simulation.runs import runs_with_trials as runs_with_trials
    from app.services.simulation.runs import trial_groups as trial_groups
    from app.services.simulation.sweep import SweepConfig as SweepConfig
    from app.services.simulation.sweep import grid as sweep_grid
    from app.services.simulation.sweep import parse_algorithms as parse_algorithms
    from app.services.simulation.sweep import parse_probabilities as parse_probabilities
    from app.services.simulation.sweep import run_sweep as run_sweep

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "batches": (
        "LocalBackend",
        "SimulationPlan",
        "TrialBackend",
    ),
    "bot": (
        "BotError",
        "play_session",
    ),
    "ray_backend": (
        "RayBackend",
        "check_address",
        "ray_connection",
    ),
    "runs": (
        "DASHBOARD_ALGORITHMS",
        "DashboardRunner",
        "MAX_DASHBOARD_TRIALS",
        "MAX_PENDING_DASHBOARD_RUNS",
        "RunError",
        "RunRequest",
        "SETTINGS",
        "get_run",
        "parse_dashboard_form",
        "progress_json",
        "recent_runs",
        "run_and_store",
        "runs_with_trials",
        "trial_groups",
    ),
    "sweep": (
        "SweepConfig",
        "parse_algorithms",
        "parse_probabilities",
        "run_sweep",
        "sweep_grid",
    ),
}
# exported under a name that says what it does: the name in its module
_SOURCE_NAMES = {"play_session": "play", "sweep_grid": "grid"}
__getattr__ = lazy_exports(__name__, _EXPORTS, _SOURCE_NAMES)


__all__ = [
    "DASHBOARD_ALGORITHMS",
    "MAX_DASHBOARD_TRIALS",
    "MAX_PENDING_DASHBOARD_RUNS",
    "SETTINGS",
    "BotError",
    "DashboardRunner",
    "LocalBackend",
    "RayBackend",
    "RunError",
    "RunRequest",
    "SimulationPlan",
    "SweepConfig",
    "TrialBackend",
    "check_address",
    "get_run",
    "parse_algorithms",
    "parse_dashboard_form",
    "parse_probabilities",
    "play_session",
    "progress_json",
    "ray_connection",
    "recent_runs",
    "run_and_store",
    "run_sweep",
    "runs_with_trials",
    "sweep_grid",
    "trial_groups",
]
