"""The ROS resources a bound tree uses, created without blocking and shared.

One :class:`RosBinding` belongs to the executor node and outlives tree reloads, so
a reloaded tree reuses the publishers, clients and subscriptions (and the last
message of every subscribed topic) of the tree it replaces; the ones nothing uses
any more are destroyed after the swap.

Threading: everything here runs on the executor's single thread (ticks and
callbacks alike), so message caches and the blackboard need no locks.
"""
from __future__ import annotations

from typing import Any, Callable

from bt_ros.ros.qos import to_profile

Listener = Callable[[Any], None]


class TopicCache:
    """The latest message of one subscription, and who wants to hear of new ones."""

    __slots__ = ("topic", "msg", "stamp", "count", "listeners", "subscription")

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.msg: Any = None
        #: Receipt time on the executor's clock (seconds), for max_age checks.
        self.stamp = 0.0
        self.count = 0
        self.listeners: list[Listener] = []
        self.subscription: Any = None


class RosBinding:
    """Factory and cache of publishers, subscriptions and clients for tree leaves."""

    def __init__(self, node: Any, clock: Callable[[], float], request_tick: Callable[[], None]) -> None:
        self.node = node
        self.clock = clock
        self.request_tick = request_tick
        self._entities: dict[tuple, Any] = {}
        self._used: set[tuple] = set()
        #: Subscriptions of the current tree whose last message is state a condition
        #: reads (not an event to wait for): the first tick waits for them to arrive.
        self._state_keys: set[tuple] = set()

    def _get(self, key: tuple, make: Callable[[], Any]) -> Any:
        self._used.add(key)
        entity = self._entities.get(key)
        if entity is None:
            entity = self._entities[key] = make()
        return entity

    # -- factories ---------------------------------------------------------------
    def publisher(self, topic: str, msg_type: type, qos: tuple) -> Any:
        return self._get(("pub", topic, msg_type, qos),
                         lambda: self.node.create_publisher(msg_type, topic, to_profile(qos)))

    def subscription(self, topic: str, msg_type: type, qos: tuple, state: bool = False) -> TopicCache:
        """The shared cache of one subscription.

        ``state=True`` (conditions): the topic carries state the tree reads, so the
        executor holds the first tick of a new tree until a message arrived (see
        :meth:`awaiting_first_message`) instead of failing on DDS discovery latency.
        """
        key = ("sub", topic, msg_type, qos)
        if state:
            self._state_keys.add(key)

        def make() -> TopicCache:
            cache = TopicCache(topic)

            def on_message(msg: Any) -> None:
                cache.msg = msg
                cache.stamp = self.clock()
                cache.count += 1
                if cache.count == 1 and key in self._state_keys:
                    self.request_tick()  # a tree waiting for its first state message may start
                for listener in tuple(cache.listeners):
                    try:
                        listener(msg)
                    except Exception as exc:  # noqa: BLE001 - would stop the executor's spin
                        self.node.get_logger().error(
                            f"listener of {topic} raised {type(exc).__name__}: {exc}")

            cache.subscription = self.node.create_subscription(msg_type, topic, on_message, to_profile(qos))
            return cache

        return self._get(key, make)

    def awaiting_first_message(self) -> list[str]:
        """Resolved names of the current tree's state topics that have had no message yet."""
        names = []
        for key in sorted(self._state_keys & self._used, key=lambda k: k[1]):
            cache = self._entities.get(key)
            if cache is not None and cache.count == 0:
                names.append(self.resolved(cache.topic))
        return list(dict.fromkeys(names))

    def service_client(self, name: str, srv_type: type) -> Any:
        return self._get(("srv", name, srv_type), lambda: self.node.create_client(srv_type, name))

    def action_client(self, name: str, action_type: type) -> Any:
        from rclpy.action import ActionClient

        return self._get(("action", name, action_type), lambda: ActionClient(self.node, action_type, name))

    # -- lifetime ----------------------------------------------------------------
    def begin(self) -> None:
        """Start recording which entities the tree being bound uses."""
        self._used = set()
        self._state_keys = set()

    def retain_used(self) -> None:
        """Destroy what the current tree does not use (after a reload)."""
        for key in [k for k in self._entities if k not in self._used]:
            self._destroy(key, self._entities.pop(key))

    def destroy_all(self) -> None:
        for key, entity in list(self._entities.items()):
            self._destroy(key, entity)
        self._entities.clear()

    def _destroy(self, key: tuple, entity: Any) -> None:
        kind = key[0]
        if kind == "pub":
            self.node.destroy_publisher(entity)
        elif kind == "sub":
            entity.listeners.clear()
            self.node.destroy_subscription(entity.subscription)
        elif kind == "srv":
            self.node.destroy_client(entity)
        elif kind == "action":
            entity.destroy()

    def resolved(self, name: str, service: bool = False) -> str:
        """The fully qualified name a relative topic or service resolves to (for messages)."""
        try:
            return self.node.resolve_service_name(name) if service else self.node.resolve_topic_name(name)
        except Exception:  # noqa: BLE001 - only used in human-readable text
            return name
