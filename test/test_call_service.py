"""The harness's service calls: a request that may be made twice is sent again while its reply
does not come; one that must not is sent once; no server is a TimeoutError naming it."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from typing import Any

import pytest
from std_srvs.srv import Trigger

from bricard_hand_driver.stack import call_service, ros_client_node

SERVICE = "slow_first"
FIRST_REPLY_S = 2.5  # the server's first answer takes this long: longer than RESEND_S
RESEND_S = 1.0


@pytest.fixture
def nodes() -> Iterator[tuple[Any, Any, list[int]]]:
    """A client node and a server node (each its own context and spin thread); the server's
    first request takes FIRST_REPLY_S, and it answers "call N" to its N-th request."""
    served: list[int] = []
    counter = itertools.count(1)

    def serve(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        n = next(counter)
        served.append(n)
        if n == 1:
            time.sleep(FIRST_REPLY_S)
        response.success, response.message = True, f"call {n}"
        return response

    with ros_client_node("call_server") as server, ros_client_node("call_client") as client:
        server.create_service(Trigger, SERVICE, serve)
        yield client, server, served


def test_a_request_that_may_be_made_twice_is_sent_again_until_answered(
        nodes: tuple[Any, Any, list[int]]) -> None:
    client_node, _, served = nodes
    client = client_node.create_client(Trigger, SERVICE)
    reply = call_service(client, Trigger.Request(), "slow_first", timeout=30,
                         resend_after=RESEND_S)
    assert len(served) >= 2, served
    # Earlier requests were given up when the next went out: the reply is the last one's.
    assert reply.message == f"call {len(served)}"


def test_a_request_that_must_not_run_twice_is_sent_once(
        nodes: tuple[Any, Any, list[int]]) -> None:
    client_node, _, served = nodes
    client = client_node.create_client(Trigger, SERVICE)
    reply = call_service(client, Trigger.Request(), "slow_first", timeout=30)
    assert reply.message == "call 1"
    assert served == [1]


def test_no_server_is_a_timeout_naming_the_service() -> None:
    with ros_client_node("call_lonely") as node:
        client = node.create_client(Trigger, "nobody_serves_this")
        with pytest.raises(TimeoutError, match="nobody_serves_this"):
            call_service(client, Trigger.Request(), "a lonely call", timeout=0.5)
