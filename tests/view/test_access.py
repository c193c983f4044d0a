"""Who may act on the 3D view (issue: the 3D view takes writes from any web page)."""

import base64
import json
import threading
from types import SimpleNamespace

import msgspec
import pytest
import viser
import websockets.datastructures
from viser import _messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.core.roles import Principal, Role
from server.view.access import WriteAccess
from server.view.view import TeachView
from tests.live import free_port
from tests.waits import HANG_S


@pytest.fixture
def server():
    server = viser.ViserServer(port=free_port(), verbose=False)
    yield server
    server.stop()


def test_with_a_token_only_tabs_that_gave_it_may_write(server):
    open_access, guarded = WriteAccess(server, None), WriteAccess(server, "s3cret")
    assert open_access.may_write(7)
    assert not guarded.may_write(7) and guarded.unlock(7, "guess") == "wrong token" and not guarded.may_write(7)
    assert guarded.unlock(7, "s3cret") is None and guarded.may_write(7) and not guarded.may_write(8)


def test_wrong_tokens_back_off_per_address_and_other_addresses_are_not_held(server):
    now = [0.0]
    access = WriteAccess(server, "s3cret", clock=lambda: now[0])
    access.addresses = {1: "10.0.0.9", 2: "10.0.0.9", 3: "10.0.0.20"}
    for guess in range(access.wrong_tokens.free + 1):
        assert access.unlock(1 + guess % 2, f"guess {guess}") == "wrong token"  # two tabs, one address
    assert "too many wrong tokens" in access.unlock(2, "s3cret")  # that address waits, even with the right one
    assert access.unlock(3, "s3cret") is None and access.may_write(3)  # another address does not
    now[0] = 2.0
    assert access.unlock(2, "s3cret") is None and access.may_write(2)


def test_a_handshake_from_another_sites_page_or_another_host_name_is_refused(server):
    access = WriteAccess(server, None, allowed_hosts=["127.0.0.1", "localhost"])
    assert access.handshake_refusal({"Host": "127.0.0.1:8080", "Origin": "http://127.0.0.1:8080"}) is None
    assert access.handshake_refusal({"Host": "127.0.0.1:8080"}) is None  # not a browser: no Origin
    assert "another origin" in access.handshake_refusal({"Host": "127.0.0.1:8080", "Origin": "https://evil.example"})
    assert "not this server" in access.handshake_refusal({"Host": "evil.example:8080"})


def test_the_view_closes_a_websocket_opened_by_another_sites_page(server):
    WriteAccess(server, None, allowed_hosts=["127.0.0.1"])
    url = f"ws://127.0.0.1:{server.get_port()}"
    protocol = [f"viser-v{viser.__version__}"]
    with connect(url, origin="https://evil.example", subprotocols=protocol) as hostile:
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                hostile.recv(timeout=60)
        assert closed.value.rcvd.code == 1008 and "another origin" in closed.value.rcvd.reason
    with connect(url, origin=f"http://127.0.0.1:{server.get_port()}", subprotocols=protocol) as own:
        assert own.recv(timeout=60)  # the scene streams in


def dragged(view: TeachView, name: str, value: float, client_id: int) -> None:
    """What viser does when a tab drags a slider: the value as the tab sent it, then the callback
    with that tab's id (setting ``.value`` here would be the server's own change)."""
    view.gui_joints[name]._impl.value = value
    view._slider_moved(name, SimpleNamespace(client_id=client_id, client=None))


def test_a_tab_without_the_token_cannot_move_the_robot(server):
    view = TeachView(server, run_clock=False, access=WriteAccess(server, "s3cret"))
    before = view.posture["LShoulderPitch"]
    dragged(view, "LShoulderPitch", before + 0.3, client_id=5)
    assert view.posture["LShoulderPitch"] == before  # refused, and the slider put back
    assert view.gui_joints["LShoulderPitch"].value == pytest.approx(before, abs=1e-3)
    view.access.unlock(5, "s3cret")
    dragged(view, "LShoulderPitch", before + 0.3, client_id=5)
    for k in range(101):  # the arm goes there on the view's clock, as an arm does
        view.step(k / 50)
    assert view.posture["LShoulderPitch"] == pytest.approx(before + 0.3)
    assert view.moved_by == "tab 5"


def test_a_control_moved_by_a_tab_without_the_token_is_put_back_and_no_other_tab_ever_sees_it(server):
    """viser sends a tab's change to every other tab before any callback: the refusal is made
    before viser applies the change (issue: every 500 is a bug, 6)."""
    view = TeachView(server, run_clock=False, access=WriteAccess(server, "s3cret"))
    handle = view.gui_joints["LShoulderPitch"]
    before = handle.value
    synced: list[dict] = []
    sync = handle._impl.sync_cb
    handle._impl.sync_cb = lambda client_id, updates: (synced.append(updates), sync(client_id, updates))
    refused = threading.Event()
    tell = view.access.refuse
    view.access.refuse = lambda event: (tell(event), refused.set())
    protocol = [f"viser-v{viser.__version__}"]
    with connect(f"ws://127.0.0.1:{server.get_port()}", subprotocols=protocol) as tab:
        moved = _messages.GuiUpdateMessage(handle._impl.uuid, {"value": before + 0.3})
        tab.send(msgspec.msgpack.encode(moved.as_serializable_dict()))
        assert refused.wait(HANG_S)
    assert handle.value == before and synced == []  # never applied, never sent to another tab
    assert view.posture["LShoulderPitch"] == before


def test_a_handshake_with_two_host_headers_is_refused_without_a_traceback(server):
    access = WriteAccess(server, None, allowed_hosts=["127.0.0.1"])
    headers = websockets.datastructures.Headers([("Host", "127.0.0.1:8080"), ("Host", "evil.example")])
    assert "one Host header" in access.handshake_refusal(headers)


def test_a_ticket_names_its_user_and_role_and_cannot_be_forged_or_kept(server):
    now = [0.0]
    access = WriteAccess(server, None, clock=lambda: now[0])
    ticket = access.issue_ticket(Principal("theo", Role.teacher, "session"))
    named = access.ticket_principal(ticket)
    assert (named.name, named.role) == ("theo", Role.teacher)
    payload, _, signature = ticket.partition(".")
    forged = base64.urlsafe_b64encode(json.dumps({"name": "theo", "role": "admin", "until": 99}).encode()).decode()
    assert access.ticket_principal(f"{forged}.{signature}") is None
    assert WriteAccess(server, None).ticket_principal(ticket) is None  # another view's key
    now[0] = 61.0
    assert access.ticket_principal(ticket) is None  # a minute to open the view with it


def test_with_logins_a_tab_is_its_tickets_user_and_a_viewers_tab_moves_nothing(server):
    """Every shared control of the view (the joint sliders, the teaching panel's buttons, the
    gizmo) is gated by the tab's role: a viewer's change is put back, a teacher's is made."""
    access = WriteAccess(server, None, allowed_hosts=["127.0.0.1"], logins_on=lambda: True)
    view = TeachView(server, run_clock=False, access=access)
    url = f"ws://127.0.0.1:{server.get_port()}"
    protocol = [f"viser-v{viser.__version__}"]
    with connect(url, subprotocols=protocol) as anonymous:  # no ticket: refused before any message
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                anonymous.recv(timeout=60)
        assert closed.value.rcvd.code == 1008 and "sign in" in closed.value.rcvd.reason
    controls = dict(server.gui._gui_input_handle_from_uuid)
    before = {uuid: handle._impl.value for uuid, handle in controls.items()}
    every_one_refused = threading.Event()
    tell = access.refuse
    refusals: list = []

    def refuse(event) -> None:
        tell(event)
        refusals.append(event)
        if len(refusals) == len(controls):
            every_one_refused.set()

    access.refuse = refuse
    viewer = access.issue_ticket(Principal("vera", Role.viewer, "session"))
    with connect(f"{url}/?ticket={viewer}", subprotocols=protocol) as tab:
        tab.recv(timeout=60)
        for uuid, handle in controls.items():
            value = not handle._impl.value if isinstance(handle._impl.value, bool) else handle._impl.value
            moved = _messages.GuiUpdateMessage(uuid, {"value": value if handle._impl.is_button else _nudged(value)})
            tab.send(msgspec.msgpack.encode(moved.as_serializable_dict()))
        assert every_one_refused.wait(HANG_S)
    assert {uuid: handle._impl.value for uuid, handle in controls.items()} == before
    teacher = access.issue_ticket(Principal("theo", Role.teacher, "session"))
    assert view.access is access
    with connect(f"{url}/?ticket={teacher}", subprotocols=protocol) as tab:
        tab.recv(timeout=60)
        [tab_id] = [i for i, p in access.principals.items() if p.name == "theo"]
        assert access.may_write(tab_id) and access.principal_of(tab_id).role is Role.teacher


def _nudged(value):
    return value + 0.01 if isinstance(value, float) else value
