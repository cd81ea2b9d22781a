"""Survive a restart of the ROS master: poll it, and register the node's services and topics again.

rospy registers a node's services and topics with the master once, when each is created. A master that
restarts (``roscore`` stopped and started again on the same port) knows none of them, so a new client
cannot find the node, although the node itself keeps running. :class:`MasterWatch` asks the master for
its pid every few seconds; when the pid changes, or the master answers again after it could not be
reached, the node's services, publications and subscriptions are registered anew, exactly as rospy did at
start-up (``registerService``, ``registerPublisher``, ``registerSubscriber`` of the master API), the private
parameters are set again, and the event is logged.
"""

from __future__ import annotations

import http.client
import logging
import threading
import xmlrpc.client
from collections.abc import Mapping
from typing import Any

import rospy
import rospy.core
import rospy.impl.registration

__all__ = ["MasterWatch", "register_again"]

logger = logging.getLogger(__name__)


class _TimeoutTransport(xmlrpc.client.Transport):
    """An XML-RPC transport whose connections give up after ``timeout`` seconds."""

    def __init__(self, timeout: float) -> None:
        super().__init__()
        self._timeout = timeout

    def make_connection(self, host: Any) -> http.client.HTTPConnection:
        connection = super().make_connection(host)
        connection.timeout = self._timeout
        return connection


def _proxy(uri: str, timeout: float) -> xmlrpc.client.ServerProxy:
    return xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout), allow_none=True)


def register_again(master_uri: str, private_params: Mapping[str, Any] | None = None, timeout: float = 5.0) -> str:
    """Register everything this node serves, publishes and subscribes with the master at ``master_uri``.

    Parameters
    ----------
    master_uri : str
    private_params : mapping, optional
        Set again under the node's name, so ``rosparam get ~name`` works as before the restart.
    timeout : float
        Seconds each call to the master may take.

    Returns
    -------
    str
        What was registered, e.g. ``"3 services, 3 publications, 0 subscriptions"``.

    Raises
    ------
    OSError, xmlrpc.client.Error
        When the master cannot be reached or refuses.
    """
    caller_id = rospy.get_name()
    node_uri = rospy.core.get_node_uri()
    master = _proxy(master_uri, timeout)
    topics = rospy.impl.registration.get_topic_manager()
    services = rospy.impl.registration.get_service_manager()
    published, subscribed, served = topics.get_publications(), topics.get_subscriptions(), services.get_services()

    def check(reply: Any, what: str) -> Any:
        code, message, value = reply
        if code != 1:
            raise xmlrpc.client.Fault(code, f"the master refused to register {what}: {message}")
        return value

    for name, uri in served:
        check(master.registerService(caller_id, name, uri, node_uri), f"service {name}")
    for name, data_type in published:
        check(master.registerPublisher(caller_id, name, data_type, node_uri), f"publication {name}")
    for name, data_type in subscribed:
        publishers = check(master.registerSubscriber(caller_id, name, data_type, node_uri), f"subscription {name}")
        # The node's own slave API connects to the publishers, as after any publisherUpdate.
        _proxy(node_uri, timeout).publisherUpdate("/master", name, publishers)
    if private_params:
        check(master.setParam(caller_id, caller_id, dict(private_params)), "the private parameters")
    return f"{len(served)} services, {len(published)} publications, {len(subscribed)} subscriptions"


class MasterWatch:
    """A daemon thread that polls the master's pid every ``period`` seconds and re-registers on a change.

    Parameters
    ----------
    master_uri : str
    period : float
        Seconds between polls; also the timeout of each poll.
    private_params : mapping, optional
        Passed to :func:`register_again`.
    """

    def __init__(self, master_uri: str, period: float, private_params: Mapping[str, Any] | None = None) -> None:
        self.master_uri = master_uri
        self.period = period
        self.private_params = dict(private_params or {})
        self._pid: int | None = None
        self._lost = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="costmap_learning_master_watch", daemon=True)

    def _master_pid(self) -> int:
        reply: Any = _proxy(self.master_uri, max(self.period, 0.5)).getPid(rospy.get_name())
        code, message, pid = reply
        if code != 1:
            raise xmlrpc.client.Fault(code, str(message))
        return int(pid)

    def start(self) -> MasterWatch:
        """Note the master's pid now and start polling."""
        try:
            self._pid = self._master_pid()
        except (OSError, xmlrpc.client.Error):
            self._lost = True
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop polling (the thread ends within one period)."""
        self._stop.set()

    def check(self) -> None:
        """Poll once: log a lost master, and register again with a restarted or returned one."""
        try:
            pid = self._master_pid()
        except (OSError, xmlrpc.client.Error) as err:
            if not self._lost:
                logger.warning(
                    "lost the ROS master at %s (%s); still serving open connections, and registering again "
                    "when it is back",
                    self.master_uri,
                    err,
                )
            self._lost = True
            return
        if pid == self._pid and not self._lost:
            return
        try:
            what = register_again(self.master_uri, self.private_params)
        except (OSError, xmlrpc.client.Error) as err:
            logger.error("the ROS master at %s is back, but registering with it failed: %s", self.master_uri, err)
            self._lost = True
            return
        logger.warning(
            "the ROS master at %s restarted (pid %s, was %s); registered %s again",
            self.master_uri,
            pid,
            self._pid,
            what,
        )
        self._pid, self._lost = pid, False

    def _run(self) -> None:
        while not self._stop.wait(self.period) and not rospy.is_shutdown():
            self.check()
