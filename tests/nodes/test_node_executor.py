"""``NodeExecutor`` (``dlmioc_ros.nodes.common``): rclpy's multi-threaded executor without its busy loop.

rclpy (Jazzy) yields a submitted callback again from every ``spin_once`` until a pool thread has
started it, rebuilding the wait set each time; while another thread holds the GIL (a solve, the
tuner's scoring) that is a busy loop of ~5 ms per callback.  These tests count wait sets per
callback under such GIL load and check that callbacks, coroutines and the shutdown still work.
The planner, whose callbacks all return at once, spins in rclpy's ``EventsExecutor`` instead.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy import executors as rclpy_executors  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.task import Future  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from dlmioc_ros.nodes.common import (  # noqa: E402
    NODE_THREADS,
    RELIABLE_QOS,
    NodeExecutor,
    make_executor,
    make_short_callback_executor,
)
from ros_isolation import wait_until  # noqa: E402


class _CountingWaitSets:
    """Counts the wait sets the executors build (rclpy makes one per wait)."""

    def __init__(self, module: Any) -> None:
        self._module, self.count = module, 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._module, name)

    def WaitSet(self, *args: Any) -> Any:  # noqa: N802 - rclpy's name
        self.count += 1
        return self._module.WaitSet(*args)


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> _CountingWaitSets:
    proxy = _CountingWaitSets(rclpy_executors._rclpy)
    monkeypatch.setattr(rclpy_executors, "_rclpy", proxy)
    return proxy


@pytest.fixture
def context(ros_env: dict[str, str]) -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    ctx.try_shutdown()


def _gil_load(stop: threading.Event) -> None:
    while not stop.is_set():  # pure Python: holds the GIL but for the switch interval
        sum(range(2000))


def _spin_with_messages(executor: rclpy_executors.Executor, context: Context, n: int) -> list[float]:
    node = Node("executor_probe", context=context)
    got: list[float] = []
    node.create_subscription(Float64MultiArray, "probe", lambda m: got.append(m.data[0]), RELIABLE_QOS)
    pub = node.create_publisher(Float64MultiArray, "probe", RELIABLE_QOS)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        wait_until(lambda: pub.get_subscription_count() > 0, 10.0, "the probe subscription")
        for k in range(n):
            pub.publish(Float64MultiArray(data=[float(k)]))
            time.sleep(0.01)
        wait_until(lambda: len(got) == n, 10.0, f"{n} messages")
    finally:
        executor.shutdown()
        spinner.join(timeout=5.0)
        node.destroy_node()
    return got


@pytest.mark.ros
def test_make_executor_is_a_node_executor(context: Context) -> None:
    executor = make_executor(context)
    assert isinstance(executor, NodeExecutor)
    executor.shutdown()


@pytest.mark.ros
def test_callbacks_under_gil_load_cost_a_few_wait_sets_each(
    context: Context, counted: _CountingWaitSets
) -> None:
    stop = threading.Event()
    load = threading.Thread(target=_gil_load, args=(stop,), daemon=True)
    load.start()
    try:
        counted.count = 0
        got = _spin_with_messages(NodeExecutor(NODE_THREADS, context=context), context, 40)
    finally:
        stop.set()
        load.join()
    assert got == [float(k) for k in range(40)]
    # idle wake-ups aside, a message takes ~3 waits (ready, taken, done); rclpy's executor
    # needed ~10 per message here (measured: 400-500 for the 40 messages)
    assert counted.count < 8 * 40, counted.count


@pytest.mark.ros
def test_a_coroutine_awaiting_a_future_is_resumed(context: Context) -> None:
    # as rclpy does it: the future is completed by another callback (here a timer), whose wake-up
    # makes the executor yield the suspended task again, which is then resubmitted
    node = Node("executor_coroutines", context=context)
    executor = NodeExecutor(NODE_THREADS, context=context)
    executor.add_node(node)
    future: Future = Future(executor=executor)
    done: list[str] = []

    async def waits() -> None:
        done.append(await future)

    def complete() -> None:
        if not future.done():
            future.set_result("resumed")

    executor.create_task(waits)
    node.create_timer(0.2, complete)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        wait_until(lambda: done == ["resumed"], 10.0, "the coroutine to resume")
    finally:
        executor.shutdown()
        spinner.join(timeout=5.0)
        node.destroy_node()


@pytest.mark.ros
def test_the_planner_spins_in_rclpys_events_executor_and_it_serves_its_callbacks(context: Context) -> None:
    """The planner's callbacks all return at once (solves run on PlanService's worker), so it runs
    in rclpy's single-threaded C++ EventsExecutor; a subscription and a timer on it are served
    in the spin_once slices run_node spins, counted and in order, and the node is removed cleanly."""
    from dlmioc_ros.nodes import planner

    assert (
        "run_node(PlannerNode, args, make_runner=make_short_callback_executor)"
        in Path(planner.__file__).read_text()
    )
    executor = make_short_callback_executor(context)
    assert type(executor).__name__ == "EventsExecutor"
    node = Node("short_callbacks", context=context)
    got: list[float] = []
    ticks: list[int] = []
    topic = "short_callbacks"
    node.create_subscription(Float64MultiArray, topic, lambda m: got.append(m.data[0]), RELIABLE_QOS)
    node.create_timer(0.01, lambda: ticks.append(1))
    pub = node.create_publisher(Float64MultiArray, topic, RELIABLE_QOS)
    executor.add_node(node)
    deadline = time.monotonic() + 10.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for value in (1.0, 2.0, 3.0):
        pub.publish(Float64MultiArray(data=[value]))
    while (len(got) < 3 or len(ticks) < 5) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert got == [1.0, 2.0, 3.0] and len(ticks) >= 5
    executor.remove_node(node)
    node.destroy_node()
