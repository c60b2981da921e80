"""Fan-out from the ROS feed (or nothing, in replay) to the page's event streams.

Each connected page has a :class:`Client` with a bounded mailbox: events are kept by
(type, executor), newest wins, so a slow page gets the latest state, never a growing
backlog, and the feed's thread never waits for a socket.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable

#: (event type, executor name, JSON text)
Event = tuple[str, str, str]


class Client:
    """One page's stream: the executor it shows and what is waiting to be sent."""

    def __init__(self, executor: str | None) -> None:
        self.executor = executor
        self._pending: OrderedDict[tuple[str, str], str] = OrderedDict()
        self._ready = threading.Condition()
        self.closed = False

    def wants(self, kind: str, name: str) -> bool:
        return kind == "fleet" or name == self.executor

    def put(self, kind: str, name: str, data: str) -> None:
        with self._ready:
            key = (kind, name)
            self._pending.pop(key, None)  # newest wins, and goes to the end (order of change)
            self._pending[key] = data
            self._ready.notify()

    def take(self, timeout: float) -> list[Event]:
        """What is waiting, after at most ``timeout`` seconds (empty: send a keep-alive)."""
        with self._ready:
            if not self._pending and not self.closed:
                self._ready.wait(timeout)
            out = [(kind, name, data) for (kind, name), data in self._pending.items()]
            self._pending.clear()
            return out

    def close(self) -> None:
        with self._ready:
            self.closed = True
            self._ready.notify()


class Hub:
    """The set of connected pages; ``publish`` is called from the feed's thread."""

    def __init__(self, max_clients: int = 16) -> None:
        self.max_clients = max_clients
        self._clients: list[Client] = []
        self._lock = threading.Lock()
        #: Events a new page starts with (set by the feed): the fleet and the chosen executor's last snapshot.
        self.snapshot_source: Callable[[str | None], list[Event]] = lambda executor: []

    def join(self, executor: str | None) -> Client | None:
        """A new stream, or None when MAX clients are connected already."""
        with self._lock:
            if len(self._clients) >= self.max_clients:
                return None
            client = Client(executor)
            self._clients.append(client)
        for event in self.snapshot_source(executor):
            client.put(*event)
        return client

    def leave(self, client: Client) -> None:
        client.close()
        with self._lock:
            if client in self._clients:
                self._clients.remove(client)

    def publish(self, kind: str, name: str, data: str) -> None:
        with self._lock:
            clients = list(self._clients)
        for client in clients:
            if client.wants(kind, name):
                client.put(kind, name, data)

    def close(self) -> None:
        with self._lock:
            clients, self._clients = list(self._clients), []
        for client in clients:
            client.close()

    @property
    def count(self) -> int:
        with self._lock:
            return len(self._clients)
