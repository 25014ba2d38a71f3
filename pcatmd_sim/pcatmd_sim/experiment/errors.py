"""Errors of the experiment subpackage (one line each, naming the node, file or namespace)."""

from __future__ import annotations

from pcatmd_control.errors import PcatmdError


class LaunchError(PcatmdError):
    """A node did not start, the graph did not connect, or a run did not finish in time."""


class NamespaceInUseError(LaunchError):
    """Nodes of another run already use the namespace a run was about to start in."""

    def __init__(self, namespace: str, users: list[str]) -> None:
        self.namespace = namespace
        self.users = list(users)
        super().__init__(f"namespace {namespace} is in use by {', '.join(users)}: "
                         "stop them or pass --namespace")


class ClockInUseError(LaunchError):
    """A lock-step run would be a second ``/clock`` publisher in its ROS domain."""

    def __init__(self, domain: int, holder: str, realtime: str = "--clock realtime") -> None:
        self.domain = domain
        self.holder = holder
        super().__init__(f"/clock of ROS_DOMAIN_ID {domain} is already published by {holder}: a second "
                         f"lock-step run would share it; use another ROS_DOMAIN_ID or {realtime}")
