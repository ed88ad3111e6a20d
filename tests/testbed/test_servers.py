"""The test bed's port choice: the ports handed to one server never collide."""

from __future__ import annotations

import socket

from testbed.servers import free_ports


def test_ports_chosen_together_are_different_and_none_is_the_next_of_another() -> None:
    # A fresh-clone run once started a server with --viser-port equal to --port: two
    # single choices in a row can return the same port, since the first is released at once.
    for _ in range(300):
        ports = free_ports(3)
        assert len(ports) == 3
        neighbours = {p + 1 for p in ports}
        assert len(set(ports)) == 3 and not neighbours & set(ports)


def test_each_port_chosen_and_the_one_after_it_can_be_bound() -> None:
    for port in free_ports(3):
        for candidate in (port, port + 1):
            with socket.socket() as s:
                s.bind(("127.0.0.1", candidate))
