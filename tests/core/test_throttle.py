"""Back-off per client address (server.core.throttle)."""

from server.core.throttle import Backoff


def test_after_the_free_failures_an_address_waits_twice_as_long_each_time_and_others_never():
    now = [0.0]
    backoff = Backoff("wrong tokens", free=3, first_wait_s=1.0, max_wait_s=8.0, clock=lambda: now[0])
    assert [backoff.failed("10.0.0.1") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert backoff.wait_s("10.0.0.1") == 0.0
    assert [backoff.failed("10.0.0.1") for _ in range(5)] == [1.0, 2.0, 4.0, 8.0, 8.0]
    assert backoff.wait_s("10.0.0.1") == 8.0 and backoff.wait_s("10.0.0.2") == 0.0
    now[0] = 5.0
    assert backoff.wait_s("10.0.0.1") == 3.0
    backoff.succeeded("10.0.0.1")
    assert backoff.wait_s("10.0.0.1") == 0.0


def test_an_address_quiet_long_enough_starts_afresh_and_the_table_is_bounded():
    now = [0.0]
    backoff = Backoff("x", free=1, forget_after_s=60.0, clock=lambda: now[0], max_addresses=100)
    backoff.failed("a")
    assert backoff.failed("a") == 1.0
    now[0] = 1000.0
    assert backoff.failed("a") == 0.0  # forgotten: its first failure again
    for k in range(1000):
        backoff.failed(f"spoofed {k}")
    assert len(backoff.failures) == 100
