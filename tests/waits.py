"""How long a test waits for what it waits for. Tests wait for events (a job's end, a page's
text), never for a time; these bounds only end a test that would otherwise hang, so a machine
whose cores are busy with other work (a second suite, a build) is slower but not red."""

import httpx

HANG_S = 1800  # a job, a worker, a server: far beyond the slowest busy-machine run seen (pipeline ~6 min at 4x load)
PAGE_S = 300  # a browser page's element or action: seconds on a busy machine, never minutes

# For tests that call a live server from outside: httpx's own default (5 s) failed on a loaded machine.
http = httpx.Client(timeout=HANG_S)


def until(condition, what: str):
    """Wait for a state a live server or robot reports (answers that arrive on their own thread):
    the condition's first true value, or AssertionError naming ``what`` after HANG_S."""
    import time

    deadline = time.monotonic() + HANG_S
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"never happened: {what}")


def until_answering(url: str, process=None) -> None:
    """Wait until the server at ``url`` answers ``/api/health`` (one starting on a busy machine can
    take a minute or more); AssertionError if its ``process`` (a Popen) ends first, or after HANG_S."""

    def answering() -> bool:
        if process is not None and process.poll() is not None:
            raise AssertionError(f"the server exited with status {process.returncode} before it answered")
        try:
            return httpx.get(f"{url}/api/health", timeout=5).status_code == 200
        except httpx.HTTPError:
            return False

    until(answering, f"{url} answering")
