"""Experimenter accounts and what they may do: the accounts themselves (``users``: creation,
roles, passwords, disabling, login checks), who may see and change which study (``access``), the
login rate limits (``login_limits``) and the dashboard's login sessions
(``dashboard_sessions``).

It may import ``app.db``; it knows no HTTP. The web and the CLI use only the names exported
here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.accounts.access import Access as Access
    from app.services.accounts.access import AccessError as AccessError
    from app.services.accounts.access import UnknownAccount as UnknownAccount
    from app.services.accounts.access import can_write as can_write
    from app.services.accounts.access import is_admin as is_admin
    from app.services.accounts.access import may_share as may_share
    from app.services.accounts.access import session_access as session_access
    from app.services.accounts.access import share as share
    from app.services.accounts.access import shared_with as shared_with
    from app.services.accounts.access import study_access as study_access
    from app.services.accounts.access import visible_study_ids as visible_study_ids
    from app.services.accounts.dashboard_sessions import active_sessions as active_dashboard_sessions
    from app.services.accounts.dashboard_sessions import end as end_dashboard_session
    from app.services.accounts.dashboard_sessions import resolve as dashboard_session_user
    from app.services.accounts.dashboard_sessions import revoke_all as revoke_dashboard_sessions
    from app.services.accounts.dashboard_sessions import start as start_dashboard_session
    from app.services.accounts.login_limits import LoginRateLimiter as LoginRateLimiter
    from app.services.accounts.users import DEMO_USERNAME as DEMO_USERNAME
    from app.services.accounts.users import authenticate as authenticate
    from app.services.accounts.users import check_password as check_password
    from app.services.accounts.users import check_username as check_username
    from app.services.accounts.users import create_user as create_user
    from app.services.accounts.users import disable_user as disable_user
    from app.services.accounts.users import list_users as list_users
    from app.services.accounts.users import reset_demo_experimenter as reset_demo_experimenter
    from app.services.accounts.users import reset_password as reset_password

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "access": (
        "Access",
        "AccessError",
        "UnknownAccount",
        "can_write",
        "is_admin",
        "may_share",
        "session_access",
        "share",
        "shared_with",
        "study_access",
        "visible_study_ids",
    ),
    "dashboard_sessions": (
        "active_dashboard_sessions",
        "dashboard_session_user",
        "end_dashboard_session",
        "revoke_dashboard_sessions",
        "start_dashboard_session",
    ),
    "login_limits": ("LoginRateLimiter",),
    "users": (
        "DEMO_USERNAME",
        "authenticate",
        "check_password",
        "check_username",
        "create_user",
        "disable_user",
        "list_users",
        "reset_demo_experimenter",
        "reset_password",
    ),
}
# exported under a name that says what it does: the name in its module
_SOURCE_NAMES = {
    "active_dashboard_sessions": "active_sessions",
    "dashboard_session_user": "resolve",
    "end_dashboard_session": "end",
    "revoke_dashboard_sessions": "revoke_all",
    "start_dashboard_session": "start",
}
__getattr__ = lazy_exports(__name__, _EXPORTS, _SOURCE_NAMES)


__all__ = [
    "DEMO_USERNAME",
    "Access",
    "AccessError",
    "LoginRateLimiter",
    "UnknownAccount",
    "active_dashboard_sessions",
    "authenticate",
    "can_write",
    "check_password",
    "check_username",
    "create_user",
    "dashboard_session_user",
    "disable_user",
    "end_dashboard_session",
    "is_admin",
    "list_users",
    "may_share",
    "reset_demo_experimenter",
    "reset_password",
    "revoke_dashboard_sessions",
    "session_access",
    "share",
    "shared_with",
    "start_dashboard_session",
    "study_access",
    "visible_study_ids",
]
