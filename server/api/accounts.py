"""Signing in and out, accounts and their roles, personal API tokens.

Until the first account exists the server is one person's (``server.core.roles``). Creating the
first account, an admin, turns logins on.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, ConfigDict, Field

from server.api.deps import ERRORS, PUBLIC, AdminDep, SessionDep, SessionRoute, SettingsDep, ViewerDep
from server.api.guard import PRINCIPAL, SESSION_COOKIE, session_cookie
from server.api.schemas import Body
from server.core.roles import ROLE_NAMES, Principal, Role, RoleName
from server.domain import accounts
from server.domain.errors import Throttled, Unauthenticated
from storage.models import Account, ApiToken

router = APIRouter(prefix="/api", tags=["accounts"], responses=ERRORS, route_class=SessionRoute)

Name = Annotated[str, Field(min_length=1, max_length=64)]
Password = Annotated[str, Field(min_length=1, max_length=accounts.MAX_PASSWORD_CHARS)]


class UserPublic(BaseModel):
    name: str
    role: RoleName
    via: str  # local, session, token or bootstrap


class AuthState(BaseModel):
    """Whether logins are on, who the request is (None: nobody signed in), and the CSRF token a
    signed-in browser's writes carry as ``X-CSRF-Token``."""

    logins: bool
    user: UserPublic | None
    csrf: str | None = None
    roles: list[str] = list(ROLE_NAMES)


class LoginRequest(Body):
    name: Name
    password: Password


class PasswordChange(Body):
    current: Password
    new: Password


class AccountCreate(Body):
    name: Name
    password: Password
    role: RoleName


class AccountUpdate(Body):
    role: RoleName | None = None
    disabled: bool | None = None
    password: Password | None = None


class AccountPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    role: str
    disabled: bool
    created_at: datetime
    created_by: str


class TokenCreate(Body):
    name: Name
    role: RoleName | None = None  # default: the owner's own


class TokenPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    role: str
    owner: str
    created_at: datetime
    last_used_at: datetime | None
    revoked_at: datetime | None
    expires_at: datetime | None


class TokenCreated(TokenPublic):
    token: str  # shown this once: only its hash is kept


def state_of(principal: Principal | None, logins: bool) -> AuthState:
    user = None if principal is None else UserPublic(name=principal.name, role=principal.role.name, via=principal.via)
    return AuthState(logins=logins, user=user, csrf=None if principal is None else principal.csrf)


def token_public(row: ApiToken, secret: str | None = None) -> TokenPublic:
    fields = {
        "id": row.id,
        "name": row.name,
        "role": row.role,
        "owner": row.account.name,
        "created_at": row.created_at,
        "last_used_at": row.last_used_at,
        "revoked_at": row.revoked_at,
        "expires_at": row.expires_at,
    }
    return TokenPublic(**fields) if secret is None else TokenCreated(**fields, token=secret)


@router.get("/auth/state", response_model=AuthState)
def auth_state(request: Request, session: SessionDep) -> AuthState:
    """Who this request is, and whether the server has logins (the web UI shows its sign-in page
    when it has and nobody is signed in)."""
    return state_of(request.scope.get("state", {}).get(PRINCIPAL), accounts.accounts_exist(session))


@router.post("/auth/login", response_model=AuthState, openapi_extra=PUBLIC)
def login(body: LoginRequest, request: Request, response: Response, session: SessionDep, settings: SettingsDep):
    """Sign in: a session cookie (HttpOnly, SameSite=Strict) and the CSRF token its writes carry.
    401 for a wrong name or password (the same answer for both); after 10 wrong ones from an
    address, that address waits, growing, as for wrong tokens (429)."""
    wrong = request.app.state.wrong_tokens
    client = request.client.host if request.client else "unknown"
    wait = wrong.wait_s(client)
    if wait > 0:
        raise Throttled(f"too many wrong passwords from {client}: try again in {math.ceil(wait)} s", wait)
    try:
        signed = accounts.sign_in(session, body.name, body.password)
    except Unauthenticated:
        wrong.failed(client)
        raise
    wrong.succeeded(client)
    session.commit()
    response.set_cookie(
        SESSION_COOKIE,
        signed.secret,
        max_age=int(settings.session_max_hours * 3600),
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
        path="/",
    )
    account = signed.row.account
    principal = Principal(account.name, Role[account.role], "session", account.id, signed.row.id, csrf=signed.row.csrf)
    return state_of(principal, True)


@router.post("/auth/logout", response_model=AuthState, openapi_extra=PUBLIC)
def logout(request: Request, response: Response, session: SessionDep) -> AuthState:
    """End this browser's session (its cookie is cleared; the session cannot be used again)."""
    principal = request.scope.get("state", {}).get(PRINCIPAL)
    if principal is not None and principal.session_id is not None:
        accounts.sign_out(session, principal.session_id)
        session.commit()
    if session_cookie(request.headers) is not None:
        response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return state_of(None, accounts.accounts_exist(session))


@router.put("/auth/password", response_model=AuthState)
def change_password(body: PasswordChange, session: SessionDep, who: ViewerDep) -> AuthState:
    """Change your own password (your other sessions end)."""
    if who.account_id is None:
        raise Unauthenticated("only an account has a password: sign in with one")
    account = session.get(Account, who.account_id)
    if account is None:
        raise Unauthenticated("your account is gone")
    accounts.verified_account(session, account.name, body.current)  # Unauthenticated when it is not theirs
    accounts.change_account(session, account.id, password=body.new)
    session.commit()
    return state_of(None, True)


@router.get("/accounts", response_model=list[AccountPublic])
def list_accounts(session: SessionDep, _: AdminDep) -> list[Account]:
    return accounts.list_accounts(session)


@router.post("/accounts", response_model=AccountPublic, status_code=201)
def create_account(body: AccountCreate, session: SessionDep, who: AdminDep) -> Account:
    """A new account. The first (which must be an admin) turns logins on: from then on every
    request needs a session or a token."""
    account = accounts.create_account(session, body.name, body.password, Role[body.role], who.name)
    session.commit()
    return account


@router.patch("/accounts/{account_id}", response_model=AccountPublic)
def update_account(account_id: int, body: AccountUpdate, session: SessionDep, _: AdminDep) -> Account:
    """Change a role, disable or enable, or set a password. A lowered or disabled account's
    sessions end at once and its tokens act with its new role; the last admin stays one."""
    role = None if body.role is None else Role[body.role]
    account = accounts.change_account(session, account_id, role, body.disabled, body.password)
    session.commit()
    return account


@router.get("/tokens", response_model=list[TokenPublic])
def list_tokens(session: SessionDep, who: ViewerDep) -> list[TokenPublic]:
    """Your tokens (an admin: everyone's), revoked ones too."""
    return [token_public(t) for t in accounts.list_tokens(session, who)]


@router.post("/tokens", response_model=TokenCreated, status_code=201)
def create_token(body: TokenCreate, session: SessionDep, who: ViewerDep) -> TokenPublic:
    """A personal token for the CLI, the bridge or a script (``Authorization: Bearer <token>``),
    with a role no higher than yours; the token is in this answer only."""
    made = accounts.create_token(session, who, body.name, None if body.role is None else Role[body.role])
    session.commit()
    return token_public(made.row, made.secret)


@router.delete("/tokens/{token_id}", response_model=TokenPublic)
def revoke_token(token_id: int, session: SessionDep, who: ViewerDep) -> TokenPublic:
    """Revoke a token of yours (an admin: anyone's): refused from the next request on."""
    row = accounts.revoke_token(session, who, token_id)
    session.commit()
    return token_public(row)
