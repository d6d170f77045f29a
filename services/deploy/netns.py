"""A throw-away lab of Linux network namespaces: "nodes" on one switch, for multi-host tests and benches.

Each node is a namespace with ``lo`` and one interface ``eth0`` holding ``10.77.0.<n>/24``; its veth
peer sits in a separate switch namespace and is enslaved to a bridge there. Nothing is added to the
caller's own namespace, so the lab cannot disturb the host's network, and deleting the namespaces
removes every interface. :meth:`Lab.unplug` / :meth:`Lab.plug` take a node's switch port down and
up (a cable pulled and put back: the node keeps its address and its processes keep running).

Needs root (CAP_NET_ADMIN) and the ``ip`` binary; :func:`unavailable_reason` says why not.
"""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
from dataclasses import dataclass, field

SUBNET = "10.77.0"


class NetnsError(RuntimeError):
    pass


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)} failed: {proc.stderr.strip()}")
    return proc


def unavailable_reason() -> str | None:
    """None when namespaces can be made here, else a sentence saying why not."""
    if shutil.which("ip") is None:
        return "the iproute2 'ip' binary is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN); run the tests as root"
    probe = f"lcprobe{secrets.token_hex(3)}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"'ip netns add' is not permitted here: {made.stderr.strip()}"
    try:
        veth = _ip("-n", probe, "link", "add", "p0", "type", "veth", "peer", "name", "p1", check=False)
        if veth.returncode != 0:
            return f"veth pairs cannot be created here: {veth.stderr.strip()}"
        br = _ip("-n", probe, "link", "add", "b0", "type", "bridge", check=False)
        if br.returncode != 0:
            return f"bridges cannot be created here: {br.stderr.strip()}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


@dataclass
class Node:
    name: str  # the role, e.g. "central"
    netns: str  # the namespace's name
    address: str  # IPv4 on eth0
    port: str  # the switch-side veth

    def exec_prefix(self) -> list[str]:
        """Command prefix that runs a program inside this node."""
        return ["ip", "netns", "exec", self.netns]


@dataclass
class Lab:
    """Namespaces made by :meth:`create`; always call :meth:`destroy` (or use ``with``)."""

    tag: str
    switch: str
    nodes: dict[str, Node] = field(default_factory=dict)

    @classmethod
    def create(cls, names: list[str]) -> "Lab":
        if not names or len(set(names)) != len(names):
            raise ValueError(f"node names must be distinct and at least one: {names}")
        if len(names) > 200:
            raise ValueError("at most 200 nodes in a lab")
        tag = secrets.token_hex(3)
        lab = cls(tag=tag, switch=f"lc{tag}sw")
        try:
            _ip("netns", "add", lab.switch)
            _ip("-n", lab.switch, "link", "add", "br0", "type", "bridge")
            _ip("-n", lab.switch, "link", "set", "br0", "up")
            for i, name in enumerate(names, start=1):
                lab._add_node(name, i)
        except Exception:
            lab.destroy()
            raise
        return lab

    def _add_node(self, name: str, index: int) -> None:
        ns, port = f"lc{self.tag}n{index}", f"p{index}"
        node = Node(name=name, netns=ns, address=f"{SUBNET}.{index}", port=port)
        _ip("netns", "add", ns)
        self.nodes[name] = node
        # create the pair inside the switch, then move one end into the node and rename it
        _ip("-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", f"e{index}")
        _ip("-n", self.switch, "link", "set", f"e{index}", "netns", ns)
        _ip("-n", ns, "link", "set", f"e{index}", "name", "eth0")
        _ip("-n", self.switch, "link", "set", port, "master", "br0")
        _ip("-n", self.switch, "link", "set", port, "up")
        _ip("-n", ns, "addr", "add", f"{node.address}/24", "dev", "eth0")
        _ip("-n", ns, "link", "set", "eth0", "up")
        _ip("-n", ns, "link", "set", "lo", "up")

    def __getitem__(self, name: str) -> Node:
        return self.nodes[name]

    def unplug(self, name: str) -> None:
        """Take the node's switch port down: its traffic stops, nothing inside it notices at once."""
        _ip("-n", self.switch, "link", "set", self.nodes[name].port, "down")

    def plug(self, name: str) -> None:
        _ip("-n", self.switch, "link", "set", self.nodes[name].port, "up")

    def destroy(self) -> None:
        """Delete every namespace of the lab (their interfaces go with them); safe to call twice."""
        for node in list(self.nodes.values()):
            _kill_inside(node.netns)
            _ip("netns", "del", node.netns, check=False)
        self.nodes.clear()
        _ip("netns", "del", self.switch, check=False)

    def __enter__(self) -> "Lab":
        return self

    def __exit__(self, *exc) -> None:
        self.destroy()


def _kill_inside(netns: str) -> None:
    """SIGKILL processes still running in a namespace we made (a failed test's leftovers)."""
    proc = _ip("netns", "pids", netns, check=False)
    for pid in proc.stdout.split():
        try:
            os.kill(int(pid), 9)
        except (ProcessLookupError, ValueError):
            pass
