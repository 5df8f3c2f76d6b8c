import numpy as np

from sitl.bus import InMemoryBus


def test_latency_and_no_echo():
    bus = InMemoryBus(3, latency_s=0.1)
    bus.publish(0.0, 0, "hello")
    bus.deliver(0.05)
    assert bus.receive(1) == ()
    bus.deliver(0.1)
    assert bus.receive(0) == ()
    assert bus.receive(1) == ("hello",)
    assert bus.receive(2) == ("hello",)
    assert bus.receive(1) == ()


def test_loss_rate_and_determinism():
    def run(seed):
        bus = InMemoryBus(5, loss=0.2, rng=np.random.default_rng(seed))
        for k in range(2000):
            bus.publish(k * 0.01, k % 5, k)
        bus.deliver(100.0)
        return bus, [bus.receive(i) for i in range(5)]

    a, got_a = run(3)
    _, got_b = run(3)
    assert got_a == got_b
    rate = a.lost / (a.sent * 4)
    assert 0.18 < rate < 0.22
    assert a.delivered + a.lost == a.sent * 4


def test_a_vehicle_taken_down_is_silent_and_deaf():
    bus = InMemoryBus(3)
    bus.take_down(2)
    bus.publish(0.0, 2, "from 2")
    bus.publish(0.0, 0, "from 0")
    bus.deliver(1.0)
    assert bus.receive(1) == ("from 0",)
    assert bus.receive(2) == ()


def test_an_endpoint_is_one_vehicles_peer_bus_on_the_simulators_clock():
    now = [0.0]
    bus = InMemoryBus(3, latency_s=0.1)
    ends = [bus.endpoint(i, lambda: now[0]) for i in range(3)]
    ends[0].publish("hello")  # type: ignore[arg-type]  # any payload travels
    bus.deliver(0.05)
    assert ends[1].drain().messages == ()
    now[0] = 0.2
    bus.deliver(0.2)
    assert ends[1].drain().messages == ("hello",) and ends[2].drain().messages == ("hello",)
    assert ends[0].drain().messages == () and ends[1].drain().messages == ()
    bus.take_down(2)
    assert ends[0].alive_peers() == {2}
