"""Who may act on the 3D view: every browser tab the view's own page opened, and, when a token is
configured, only the tabs that typed it into their own Access panel may move the robot or save.

viser's websocket checks neither Origin nor Host, so a page on another site could connect to the
view's port from a researcher's browser and record demos; each connection's handshake is checked
here as the API's guard checks a request, and a refused one is closed before its first message."""

from __future__ import annotations

import hmac
import time
from collections import deque
from collections.abc import Callable
from urllib.parse import urlsplit

import viser

from server.config import host_name

GUESSES_PER_WINDOW = 5  # wrong tokens, from all tabs together, before guessing pauses
GUESS_WINDOW_S = 60.0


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
        self.clock = clock
        self.wrong_guesses: deque[float] = deque()
        self.server = server
        # viser's own connect callbacks run after the client's first camera message, later than a
        # hostile page's first GUI message could arrive; its websocket server's run before any.
        server._websock_server.on_client_connect(self._check_handshake)
        server._websock_server.on_client_disconnect(self._forget)
        if token:
            server.on_client_connect(self._ask_for_token)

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
        host = headers.get("Host", "")
        if self.hosts is not None and host_name(host).lower() not in self.hosts:
            return f"host {host!r} is not this server"
        origin = headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc.lower() != host.lower():
            return f"a page from another origin ({origin}) may not use the 3D view"
        return None

    def unlock(self, client_id: int, given: str) -> str | None:
        """Let ``client_id`` write if ``given`` is the token; None when it did, else why not (a
        wrong token, or too many wrong tokens lately: guessing pauses, whoever guesses)."""
        now = self.clock()
        while self.wrong_guesses and now - self.wrong_guesses[0] > GUESS_WINDOW_S:
            self.wrong_guesses.popleft()
        if len(self.wrong_guesses) >= GUESSES_PER_WINDOW:
            wait = GUESS_WINDOW_S - (now - self.wrong_guesses[0])
            return f"too many wrong tokens: try again in {wait:.0f} s"
        if self.token and hmac.compare_digest(given.encode(), self.token.encode()):
            self.allowed.add(client_id)
            return None
        self.wrong_guesses.append(now)
        return "wrong token"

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
        reason = self.handshake_refusal(request.headers) if request is not None else "no handshake"
        if reason is not None:
            self.refused.add(client.client_id)
            if connection is not None:
                await connection.close(1008, reason[:120])

    def _forget(self, client) -> None:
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
