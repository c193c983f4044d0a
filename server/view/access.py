"""Who may act on the 3D view, tab by tab, by the same roles as the API (``server.core.roles``).

With accounts, a tab is whoever the web UI's signed-in user is: the UI asks the API for a
ticket (``issue_ticket``: their name and role, signed, valid for a minute), which the view's URL
hands to the websocket's handshake. A handshake without a valid ticket is refused. A tab moves
the robot or saves only with a teacher's role or above; a viewer's tab only watches. Without
accounts, every tab is the local user. When a token is configured, a tab may write only once its
Access panel was given the token.

viser's websocket checks neither Origin nor Host, so a page on another site could connect to the
view's port from a researcher's browser and record demos; each connection's handshake is checked
here as the API's guard checks a request, and a refused one is closed before its first message."""

from __future__ import annotations

import base64
import hmac
import json
import secrets
import time
import weakref
from collections.abc import Callable
from urllib.parse import parse_qs, urlsplit

import viser
from viser import _messages
from viser.infra import ClientId

from server.config import host_name
from server.core.roles import BOOTSTRAP, Principal, Role, local_principal
from server.core.throttle import Backoff

_GATES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # server → the gate on its GUI updates


TICKET_S = 60.0  # how long a ticket may wait for its tab's handshake


class WriteAccess:
    def __init__(
        self,
        server: viser.ViserServer,
        token: str | None,
        allowed_hosts: list[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        logins_on: Callable[[], bool] = lambda: False,
    ) -> None:
        self.token = token
        self.hosts = {h.lower() for h in allowed_hosts} if allowed_hosts is not None else None
        self.logins_on = logins_on
        self.clock = clock
        self.key = secrets.token_bytes(32)  # tickets are this process's: it issues and checks them
        self.principals: dict[int, Principal] = {}  # each tab's, from its handshake (or its Access panel)
        self.refused: set[int] = set()
        self.wrong_tokens = Backoff("wrong tokens in the 3D view", clock=clock)
        self.addresses: dict[int, str] = {}  # each tab's client address, from its handshake
        self.server = server
        # viser's own connect callbacks run after the client's first camera message, later than a
        # hostile page's first GUI message could arrive; its websocket server's run before any.
        server._websock_server.on_client_connect(self._check_handshake)
        server._websock_server.on_client_disconnect(self._forget)
        if token:
            server.on_client_connect(self._ask_for_token)
        self._gate_shared_controls()

    def principal_of(self, client_id: int) -> Principal:
        """Who the tab is (a tab the handshake did not name: the local user without accounts)."""
        return self.principals.get(client_id) or local_principal(writes_need_token=bool(self.token))

    def may_write(self, client_id: int | None) -> bool:
        """Whether ``client_id`` may move the robot or save (None: the server itself, putting a
        control back): a teacher or above."""
        if client_id is None:
            return True
        if client_id in self.refused:
            return False
        return self.principal_of(client_id).may(Role.teacher)

    def issue_ticket(self, principal: Principal) -> str:
        """A ticket for a tab of ``principal``'s: their name and role, signed, valid TICKET_S."""
        body = json.dumps({"name": principal.name, "role": principal.role.name, "until": self.clock() + TICKET_S})
        payload = base64.urlsafe_b64encode(body.encode()).decode()
        return f"{payload}.{self._signature(payload)}"

    def ticket_principal(self, ticket: str) -> Principal | None:
        """Who a ticket names, if this view signed it and it has not run out."""
        payload, _, signature = ticket.partition(".")
        if not hmac.compare_digest(signature.encode(), self._signature(payload).encode()):
            return None
        try:
            body = json.loads(base64.urlsafe_b64decode(payload.encode()))
            role, until, name = Role[body["role"]], float(body["until"]), str(body["name"])
        except (ValueError, KeyError, TypeError):
            return None
        return Principal(name, role, "session") if until >= self.clock() else None

    def _signature(self, payload: str) -> str:
        return hmac.new(self.key, payload.encode(), "sha256").hexdigest()

    def handshake_refusal(self, headers) -> str | None:
        """Why a websocket handshake with these headers is refused (None: accepted): a Host that
        is not this server (DNS rebinding), an Origin that is another site's page."""
        hosts, origins = _all(headers, "Host"), _all(headers, "Origin")
        if len(hosts) != 1 or len(origins) > 1:  # which one would be believed? (a proxy and we could differ)
            return "a handshake has one Host header and at most one Origin"
        host, origin = hosts[0], origins[0] if origins else None
        if self.hosts is not None and host_name(host).lower() not in self.hosts:
            return f"host {host!r} is not this server"
        if origin is not None and urlsplit(origin).netloc.lower() != host.lower():
            return f"a page from another origin ({origin}) may not use the 3D view"
        return None

    def unlock(self, client_id: int, given: str) -> str | None:
        """Let ``client_id`` write if ``given`` is the token; None when it did, else why not (a
        wrong token, or too many from the tab's address lately: that address waits, growing, as
        the API's guard makes it wait; other addresses do not)."""
        address = self.addresses.get(client_id, "unknown")
        wait = self.wrong_tokens.wait_s(address)
        if wait > 0:
            return f"too many wrong tokens: try again in {wait:.0f} s"
        if self.token and hmac.compare_digest(given.encode(), self.token.encode()):
            self.wrong_tokens.succeeded(address)
            self.principals[client_id] = BOOTSTRAP
            return None
        self.wrong_tokens.failed(address)
        return "wrong token"

    def _gate_shared_controls(self) -> None:
        """A change to a shared control (the sliders, the gizmo, every button of the panel) from a
        tab that may not write is dropped before viser applies it, and that tab gets the value
        back: viser sends a tab's change to every other tab before any callback runs, so a
        callback's refusal would come after the others had seen it. (Each tab's own controls,
        its Access panel, are the tab's: viser handles those apart.)"""
        interface = self.server._websock_server
        apply_update = self.server.gui._handle_gui_updates
        # One gate per server, the newest access's: viser's own handler, or the gate before this one.
        interface.unregister_handler(_messages.GuiUpdateMessage, _GATES.pop(self.server, apply_update))

        async def gated(client_id: ClientId, message: _messages.GuiUpdateMessage) -> None:
            if self.may_write(client_id):
                await apply_update(client_id, message)
                return
            handle = self.server.gui._gui_input_handle_from_uuid.get(message.uuid)
            if handle is None:
                return
            client = self.server.get_clients().get(client_id)
            if client is not None and not handle._impl.is_button:
                client._websock_connection.queue_message(
                    _messages.GuiUpdateMessage(message.uuid, {"value": handle._impl.value})
                )
            self.refuse(viser.GuiEvent(client, client_id, handle))

        interface.register_handler(_messages.GuiUpdateMessage, gated)
        _GATES[self.server] = gated

    def denies(self, event) -> bool:
        """Whether the tab behind a GUI ``event`` may not make its change; if so, it is told why."""
        if self.may_write(event.client_id):
            return False
        self.refuse(event)
        return True

    def refuse(self, event) -> None:
        """Tell the tab whose change was not made why."""
        if event.client is None or event.client_id in self.refused:
            return
        if event.client_id in self.principals or not self.token:
            who = self.principal_of(event.client_id)
            title, why = "Teacher role needed", f"{who.name} is a {who.role.name}: this tab only watches"
        else:
            title, why = "Token needed", "type the server's token in the Access panel to move the robot or save"
        event.client.add_notification(title, why, color="red", auto_close_seconds=6)

    async def _check_handshake(self, client) -> None:
        # viser passes callbacks no handshake; its server keeps each client's websockets connection.
        connection = self.server._websock_server._live_connections.get(client.client_id)
        request = getattr(connection, "request", None)
        remote = getattr(connection, "remote_address", None)
        self.addresses[client.client_id] = str(remote[0]) if remote else "unknown"
        reason = self.handshake_refusal(request.headers) if request is not None else "no handshake"
        if reason is None and request is not None:
            reason = self._take_ticket(client.client_id, request.path)
        if reason is not None:
            self.refused.add(client.client_id)
            if connection is not None:
                await connection.close(1008, reason[:120])

    def _take_ticket(self, client_id: int, path: str) -> str | None:
        """Name the tab by the ticket its websocket's URL carries; why it is refused, where
        logins are on and it carries no valid one."""
        given = parse_qs(urlsplit(path).query).get("ticket", [""])[0]
        principal = self.ticket_principal(given) if given else None
        if principal is not None:
            self.principals[client_id] = principal
            return None
        return "sign in on the web UI and open the 3D view from there" if self.logins_on() else None

    def _forget(self, client) -> None:
        self.addresses.pop(client.client_id, None)
        self.principals.pop(client.client_id, None)
        self.refused.discard(client.client_id)

    def _ask_for_token(self, client: viser.ClientHandle) -> None:
        if client.client_id in self.principals or self.logins_on():  # its ticket named it
            return
        with client.gui.add_folder("Access", order=-1):
            gui_token = client.gui.add_text(
                "Token", "", hint="the server's TEACHBENCH_TOKEN: needed to move the robot or save"
            )
            gui_unlock = client.gui.add_button("Unlock")

        @gui_unlock.on_click
        def _(_) -> None:
            problem = self.unlock(client.client_id, gui_token.value)
            gui_token.value = ""  # type: ignore[misc]  # viser: setter apart from getter
            if problem is None:
                client.add_notification("Unlocked", "this tab may move the robot and save", auto_close_seconds=4)
            else:
                client.add_notification(problem.capitalize(), "nothing is moved or saved from this tab", color="red")


def _all(headers, name: str) -> list[str]:
    """Every value of header ``name`` (websockets' Headers holds repeats; a dict holds one)."""
    if hasattr(headers, "get_all"):
        return list(headers.get_all(name))
    return [headers[name]] if name in headers else []
