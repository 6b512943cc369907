"""bridge.link on loopback UDP: what waits to be read, and the lockstep spin that reads it."""

from __future__ import annotations

import socket
import threading
import time

from sitl_harness import free_udp_port

from bridge.link import Link


def test_a_link_says_whether_a_datagram_waits_and_the_spin_takes_one_as_it_comes():
    port = free_udp_port()
    link = Link(f"udpin:127.0.0.1:{port}", 0.0, spin=0.5)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert not link.ready() and link.recv() is None
        sender.sendto(b"first", ("127.0.0.1", port))
        give_up = time.monotonic() + 2.0
        while not link.ready() and time.monotonic() < give_up:
            time.sleep(0.001)
        assert link.ready() and link.recv() == b"first"
        assert not link.ready()  # read: nothing waits any more
        link.timeout = 0.5  # all of it spent spinning: a datagram sent meanwhile is taken
        later = threading.Timer(0.05, sender.sendto, (b"second", ("127.0.0.1", port)))
        later.start()
        assert link.recv() == b"second"
        later.join()
        assert link.received == 2 and not link.ready()
    finally:
        sender.close()
        link.close()
