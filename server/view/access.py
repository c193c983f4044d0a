"""Who may act on the 3D view: every browser tab the view's own page opened, and, when a token is
configured, only the tabs that typed it into their own Access panel may move the robot or save.

viser's websocket checks neither Origin nor Host, so a page on another site could connect to the
view's port from a researcher's browser and record demos; each connection's handshake is checked
here as the API's guard checks a request, and a refused one is closed before its first message."""

from __future__ import annotations

import hmac
import time
import weakref
from collections.abc import Callable
from urllib.parse import urlsplit

import viser
from viser import _messages
from viser.infra import ClientId

from server.config import host_name
from server.core.throttle import Backoff

_GATES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # server → the gate on its GUI updates


class WriteAccess:
    def __init__(
        self,
        server: viser.ViserServer,
        token: str | None,
        allowed_hosts: list[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.token = token
        self.hosts = {h.lower() for h in allowed_hosts} if allowed_hosts is not None else None
        self.allowed: set[int] = set()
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

    def may_write(self, client_id: int | None) -> bool:
        """Whether ``client_id`` may move the robot or save (None: the server itself, putting a
        control back)."""
        if client_id is None:
            return True
        if client_id in self.refused:
            return False
        return not self.token or client_id in self.allowed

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
            self.allowed.add(client_id)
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
        if event.client is not None and event.client_id not in self.refused:
            event.client.add_notification(
                "Token needed",
                "type the server's token in the Access panel to move the robot or save",
                color="red",
                auto_close_seconds=6,
            )

    async def _check_handshake(self, client) -> None:
        # viser passes callbacks no handshake; its server keeps each client's websockets connection.
        connection = self.server._websock_server._live_connections.get(client.client_id)
        request = getattr(connection, "request", None)
        remote = getattr(connection, "remote_address", None)
        self.addresses[client.client_id] = str(remote[0]) if remote else "unknown"
        reason = self.handshake_refusal(request.headers) if request is not None else "no handshake"
        if reason is not None:
            self.refused.add(client.client_id)
            if connection is not None:
                await connection.close(1008, reason[:120])

    def _forget(self, client) -> None:
        self.addresses.pop(client.client_id, None)
        self.allowed.discard(client.client_id)
        self.refused.discard(client.client_id)

    def _ask_for_token(self, client: viser.ClientHandle) -> None:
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
