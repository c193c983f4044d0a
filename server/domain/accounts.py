"""Accounts, their personal API tokens and browser sessions: creating them, proving who someone is,
and ending what should end.

Passwords are kept as argon2id hashes (argon2-cffi's defaults). Tokens and session cookies are
random secrets, 32 bytes from ``secrets``, of which only a SHA-256 is kept: a secret that long
needs no slow hash, and a stolen database holds nothing that signs in. Logins turn on with the
first account. Until then the server is one person's (``server.core.roles``).
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass
from datetime import timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session, joinedload

from server.core.errors import Conflict, Forbidden, Invalid, NotFound, Unauthenticated
from server.core.roles import RESERVED_NAMES, Principal, Role
from server.domain.errors import get_or_raise
from storage.models import Account, ApiToken, LoginSession, now

NAME = re.compile(r"[^\W_][\w.-]{0,63}")  # letters of any script, digits, '.', '_', '-'; no spaces
MIN_PASSWORD_CHARS = 10
MAX_PASSWORD_CHARS = 1024  # argon2 hashes any length; a megabyte's worth would only be work
TOKEN_PREFIX = "tb_"  # a teachbench token is recognisable in a leaked file or a log
SEEN_EVERY_S = 60.0  # a session's or token's last use is written at most this often, not per request

_hasher = PasswordHasher()
# Verified against when the name is unknown, so the answer takes as long as for a known name.
_NOBODY_HASH = _hasher.hash(secrets.token_urlsafe(16))


def sha256(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def new_secret() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def accounts_exist(session: Session) -> bool:
    """Whether logins are on: there is at least one account."""
    return session.scalar(select(Account.id).limit(1)) is not None


def check_name(name: str) -> str:
    if not NAME.fullmatch(name):
        raise Invalid("name: 1–64 letters, digits, '.', '_' or '-' (no spaces), starting with a letter or digit")
    if name.lower() in RESERVED_NAMES:
        raise Invalid(f"name: {name!r} is reserved")
    return name


def check_password(password: str) -> str:
    if not MIN_PASSWORD_CHARS <= len(password) <= MAX_PASSWORD_CHARS:
        raise Invalid(f"password: {MIN_PASSWORD_CHARS}–{MAX_PASSWORD_CHARS} characters")
    return password


def create_account(session: Session, name: str, password: str, role: Role, by: str) -> Account:
    """A new account. The first one must be an admin: it turns logins on, and someone must then
    be able to manage the rest."""
    check_name(name)
    check_password(password)
    first = not accounts_exist(session)
    if first and role is not Role.admin:
        raise Invalid("role: the first account turns logins on and must be an admin")
    if session.scalar(select(Account.id).where(Account.name.ilike(name))) is not None:
        raise Conflict(f"an account named {name!r} exists", "duplicate_account")
    account = Account(name=name, role=role.name, password_hash=_hasher.hash(password), created_by=by)
    session.add(account)
    session.flush()
    return account


def change_account(
    session: Session,
    account_id: int,
    role: Role | None = None,
    disabled: bool | None = None,
    password: str | None = None,
) -> Account:
    """Change an account's role, whether it may sign in, or its password. A change that would
    leave no admin able to sign in is refused. Lowering a role or disabling ends the account's
    sessions and caps its tokens at once."""
    account = get_or_raise(session, Account, account_id)
    new_role = Role[account.role] if role is None else role
    new_disabled = account.disabled if disabled is None else disabled
    if (
        Role[account.role] is Role.admin
        and (new_role is not Role.admin or new_disabled)
        and not _other_admin(session, account.id)
    ):
        raise Conflict("this is the last admin who can sign in: make another admin first", "last_admin")
    lowered = new_role < Role[account.role] or (new_disabled and not account.disabled)
    account.role, account.disabled = new_role.name, new_disabled
    if password is not None:
        account.password_hash = _hasher.hash(check_password(password))
    if lowered or password is not None:
        session.execute(delete(LoginSession).where(LoginSession.account_id == account.id))
    session.flush()
    return account


def _other_admin(session: Session, account_id: int) -> bool:
    query = select(Account.id).where(Account.role == "admin", ~Account.disabled, Account.id != account_id)
    return session.scalar(query.limit(1)) is not None


def list_accounts(session: Session) -> list[Account]:
    return list(session.scalars(select(Account).order_by(Account.id)))


# --- signing in ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SignedIn:
    secret: str  # the cookie's value: never stored
    row: LoginSession


def verified_account(session: Session, name: str, password: str) -> Account:
    """The account ``name`` if ``password`` is theirs and it may sign in; Unauthenticated
    otherwise, the same answer (and, by hashing against a stand-in, about the same time) for an
    unknown name and a wrong password."""
    account = session.scalar(select(Account).where(Account.name == name)) if len(name) <= 64 else None
    try:
        _hasher.verify(account.password_hash if account is not None else _NOBODY_HASH, password[:MAX_PASSWORD_CHARS])
        verified = account is not None and not account.disabled
    except (VerificationError, InvalidHashError):
        verified = False
    if not verified or account is None:
        raise Unauthenticated("wrong name or password")
    if _hasher.check_needs_rehash(account.password_hash):
        account.password_hash = _hasher.hash(password)
    return account


def sign_in(session: Session, name: str, password: str) -> SignedIn:
    """A new browser session for ``name`` if ``password`` is theirs (``verified_account``)."""
    account = verified_account(session, name, password)
    secret = new_secret()
    row = LoginSession(account_id=account.id, secret_sha256=sha256(secret), csrf=secrets.token_urlsafe(24))
    session.add(row)
    session.flush()
    return SignedIn(secret, row)


def sign_out(session: Session, session_id: int) -> None:
    session.execute(delete(LoginSession).where(LoginSession.id == session_id))


@dataclass(frozen=True)
class SessionLimits:
    idle: timedelta
    longest: timedelta


def session_principal(session: Session, secret: str, limits: SessionLimits) -> tuple[Principal, bool] | None:
    """Who a session cookie is, and whether its last use is old enough to be written again; None
    when it is unknown, expired (idle too long, or older than the longest a session lasts; then
    it is deleted) or its account is disabled."""
    query = select(LoginSession).options(joinedload(LoginSession.account))  # one query a request, not two
    row = session.scalar(query.where(LoginSession.secret_sha256 == sha256(secret)))
    if row is None:
        return None
    at = now()
    if at - row.last_seen_at > limits.idle or at - row.created_at > limits.longest or row.account.disabled:
        return None
    principal = Principal(
        row.account.name, Role[row.account.role], "session", row.account_id, session_id=row.id, csrf=row.csrf
    )
    return principal, (at - row.last_seen_at).total_seconds() > SEEN_EVERY_S


def end_expired_sessions(session: Session, limits: SessionLimits) -> int:
    at = now()
    gone = delete(LoginSession).where(
        (LoginSession.last_seen_at < at - limits.idle) | (LoginSession.created_at < at - limits.longest)
    )
    return session.execute(gone).rowcount or 0  # type: ignore[attr-defined]


def seen(session: Session, session_id: int | None = None, token_id: int | None = None) -> None:
    """Write a session's or a token's last use."""
    if session_id is not None:
        session.execute(update(LoginSession).where(LoginSession.id == session_id).values(last_seen_at=now()))
    if token_id is not None:
        session.execute(update(ApiToken).where(ApiToken.id == token_id).values(last_used_at=now()))


def csrf_matches(principal: Principal, given: str | None) -> bool:
    return principal.csrf is not None and given is not None and hmac.compare_digest(given, principal.csrf)


# --- personal API tokens ------------------------------------------------------------------------


@dataclass(frozen=True)
class NewToken:
    secret: str  # shown once, never stored
    row: ApiToken


def create_token(
    session: Session, owner: Principal, name: str, role: Role | None = None, lasts: timedelta | None = None
) -> NewToken:
    """A personal token of ``owner``'s account, acting with ``role`` (their own when not given),
    which may not be above theirs; it ends after ``lasts`` (None: when revoked)."""
    if owner.account_id is None:
        raise Invalid("tokens belong to accounts: create an account and sign in with it first")
    role = owner.role if role is None else role
    if role > owner.role:
        raise Forbidden(f"a token's role may not be above its owner's ({owner.role.name})")
    name = name.strip()
    if not 1 <= len(name) <= 64:
        raise Invalid("name: 1–64 characters")
    secret = new_secret()
    expires = None if lasts is None else now() + lasts
    row = ApiToken(
        account_id=owner.account_id, name=name, role=role.name, secret_sha256=sha256(secret), expires_at=expires
    )
    session.add(row)
    session.flush()
    return NewToken(secret, row)


def token_principal(session: Session, secret: str) -> tuple[Principal, bool] | None:
    """Who a personal token is (with the lower of its role and its owner's, so lowering an
    account's role lowers its tokens at once), and whether its last use should be written; None
    when it is unknown, revoked or its account is disabled."""
    query = select(ApiToken).options(joinedload(ApiToken.account))
    row = session.scalar(query.where(ApiToken.secret_sha256 == sha256(secret)))
    if row is None or row.revoked_at is not None or row.account.disabled:
        return None
    if row.expires_at is not None and row.expires_at <= now():
        return None
    role = min(Role[row.role], Role[row.account.role])
    principal = Principal(row.account.name, role, "token", row.account_id, token_id=row.id)
    stale = row.last_used_at is None or (now() - row.last_used_at).total_seconds() > SEEN_EVERY_S
    return principal, stale


def list_tokens(session: Session, principal: Principal) -> list[ApiToken]:
    """The tokens ``principal`` may see: their own; an admin's, everyone's."""
    query = select(ApiToken).order_by(ApiToken.id)
    if not principal.may(Role.admin):
        query = query.where(ApiToken.account_id == principal.account_id)
    return list(session.scalars(query))


def revoke_token(session: Session, principal: Principal, token_id: int) -> ApiToken:
    """Revoke a token (its owner's, or anyone's for an admin): refused at once from then on."""
    row = get_or_raise(session, ApiToken, token_id)
    if row.account_id != principal.account_id and not principal.may(Role.admin):
        raise NotFound(f"no api_token with id {token_id}")  # another's token is not even named
    if row.revoked_at is None:
        row.revoked_at = now()
    session.flush()
    return row


LINK_TOKEN_LASTS = timedelta(hours=24)  # a robot link's token, revoked at disconnect, ends by then anyway


def link_credential(session: Session, operator: Principal, bootstrap_token: str | None) -> str | None:
    """The bearer token a robot link stores what it records with, as ``operator``: a token of
    theirs made for it (revoked when the link disconnects: ``revoke_secret``), or, without
    accounts, the bootstrap token (None where writes need none)."""
    if operator.account_id is None:
        return bootstrap_token
    made = create_token(session, operator, "robot link", lasts=LINK_TOKEN_LASTS)
    session.commit()
    return made.secret


def revoke_secret(session: Session, secret: str | None) -> None:
    """Revoke the personal token ``secret`` is, if it is one (the bootstrap token is not)."""
    if secret is None:
        return
    session.execute(
        update(ApiToken)
        .where(ApiToken.secret_sha256 == sha256(secret), ApiToken.revoked_at.is_(None))
        .values(revoked_at=now())
    )
    session.commit()
