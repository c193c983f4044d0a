import importlib
import pkgutil

from fastapi import APIRouter
from fastapi.testclient import TestClient
from sqlalchemy import event

import server.api
from server.api.deps import SessionRoute
from tests.api.factories import demo_body


def test_every_session_a_request_opens_is_closed_before_its_answer_is_sent(client):
    """A read, a write in a worker thread, a domain refusal raised in the route and a body that
    fails validation: each request's session is closed before the answer starts to go out (a
    refused edit's transaction must end before another request can wait for its lock), and its
    connection is back in the pool by the time the client has it. Only the requests' own
    connections are watched: the app's background work (compaction at start-up, the job sweep)
    may hold one of the pool's at any moment."""
    make_session = client.app.state.sessions
    opened, closed, connections = [], [], []

    def tracked_session():
        session = make_session()
        close = session.close

        def close_and_note() -> None:
            closed.append(session)
            close()

        session.close = close_and_note
        event.listen(session, "after_begin", lambda _session, _transaction, connection: connections.append(connection))
        opened.append(session)
        return session

    client.app.state.sessions = tracked_session
    closed_when_answered = []

    async def watched_app(scope, receive, send):
        async def watched_send(message):
            if message["type"] == "http.response.start":
                closed_when_answered.append(closed == opened)
            await send(message)

        await client.app(scope, receive, watched_send)

    watched = TestClient(watched_app, base_url="http://127.0.0.1")  # the app already runs: no lifespan here
    answers = []
    for method, path, body in (
        ("GET", "/api/demos", None),
        ("POST", "/api/demos", demo_body()),
        ("GET", "/api/demos/999999", None),
        ("POST", "/api/demos", {**demo_body(), "samples": [[0.0] * 4]}),
    ):
        answers.append(watched.request(method, path, json=body).status_code)
        # The guard's look-up of who is asking (it closes at once), then the route's own session.
        assert len(opened) == 2 * len(answers), path
        assert closed_when_answered == [True] * len(answers), path
        assert connections and all(connection.closed for connection in connections), path
    assert answers == [200, 201, 404, 422]


def test_every_api_route_closes_the_sessions_it_opens():
    """SessionDep works in any route of the API: each router makes SessionRoutes (get_db refuses
    to open a session for any other route, which would never close it)."""
    routers = []
    for module in pkgutil.iter_modules(server.api.__path__):
        loaded = importlib.import_module(f"server.api.{module.name}")
        routers += [value for value in vars(loaded).values() if isinstance(value, APIRouter)]
    routes = [route for router in routers for route in router.routes]
    assert len(routers) >= 16 and len(routes) > 80
    assert [route.path for route in routes if not isinstance(route, SessionRoute)] == []
