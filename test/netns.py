"""Two "computers" on one machine: network namespaces joined by a veth pair, and DDS between them.

Each :class:`Host` is a network namespace with its loopback up and one end of a veth pair
(``10.213.<n>.1/24`` and ``.2/24``; the subnet exists only inside the two namespaces, so no
packet ever leaves them). Processes run in a host through ``ip netns exec``. Names carry this
process's PID, so parallel runs never share a namespace; :func:`two_hosts` always deletes both
namespaces (deleting a namespace deletes its veth end, and with it the pair), and deletes those
a killed earlier run left behind (a PID that no longer runs).

:func:`dds_env` is the environment of a ROS 2 process on a host, as users deploy over a network:
Fast DDS with a UDPv4 transport only (no shared memory: it would join the hosts through
/dev/shm whatever the link does), discovery by unicast initial peers (the other host, and
this one for the processes on the same host), ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``.

Needs root and iproute2 (``ip netns``): :func:`unavailable` says why not, for a skip.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

PREFIX = "reldist"  # namespace and veth names: reldist<pid><a|b>, reldistv<pid><a|b>
_NAME = re.compile(rf"{PREFIX}(\d+)[ab]$")


@dataclass(frozen=True)
class Host:
    """One network namespace: ``name``, its veth end ``veth`` and that end's IPv4 ``address``."""

    name: str
    veth: str
    address: str

    def command(self, argv: list[str]) -> list[str]:
        """``argv`` run inside this host (``ip netns exec``: the program itself, not a shell)."""
        return ["ip", "netns", "exec", self.name, *argv]


@dataclass(frozen=True)
class Link:
    """Two hosts joined by a veth pair."""

    a: Host
    b: Host

    def set_up(self, up: bool, host: Host | None = None) -> None:
        """Bring ``host``'s veth end (default: a's) up or down: the cable plugged in or pulled.

        Down, that end and its peer lose carrier and packets between the hosts are dropped;
        each host still reaches its own address (local traffic goes through its loopback).
        """
        h = host or self.a
        ip("-n", h.name, "link", "set", h.veth, "up" if up else "down")


def ip(*args: str) -> str:
    """Run ``ip ARGS``; its stdout. Raises RuntimeError with stderr on failure."""
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10.0, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip() or done.returncode}")
    return done.stdout


def unavailable() -> str | None:
    """Why two hosts cannot be made here (not root, no iproute2, no netns or veth), or None."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    if shutil.which("ip") is None:
        return "iproute2 is not installed (no `ip` command)"
    probe = f"{PREFIX}{os.getpid()}probe"
    try:
        ip("netns", "add", probe)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        return f"`ip netns add` fails here: {exc}"
    try:  # a veth pair inside it (the kernel may lack veth)
        ip("-n", probe, "link", "add", "probe0", "type", "veth", "peer", "name", "probe1")
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        return f"no veth pair in a network namespace here: {exc}"
    finally:
        _delete(probe)
    return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _delete(name: str) -> None:
    """Delete namespace ``name`` after ending what still runs in it (only our own processes)."""
    with contextlib.suppress(RuntimeError, OSError, subprocess.TimeoutExpired):
        for pid in ip("netns", "pids", name).split():
            with contextlib.suppress(ProcessLookupError, ValueError):
                os.kill(int(pid), 9)
    with contextlib.suppress(RuntimeError, OSError, subprocess.TimeoutExpired):
        ip("netns", "delete", name)


def reap_stale() -> list[str]:
    """Delete the namespaces of earlier runs whose process is gone (a run that was SIGKILLed)."""
    gone = []
    for line in ip("netns", "list").splitlines():
        name = line.split()[0] if line.split() else ""
        m = _NAME.match(name)
        if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
            _delete(name)
            gone.append(name)
    return gone


@contextlib.contextmanager
def two_hosts() -> Iterator[Link]:
    """Namespaces ``a`` and ``b`` of this process, joined by a veth pair; deleted afterwards."""
    pid = os.getpid()
    subnet = f"10.213.{pid % 250 + 1}"  # private, and only inside these two namespaces
    a = Host(f"{PREFIX}{pid}a", f"{PREFIX}v{pid}a", f"{subnet}.1")
    b = Host(f"{PREFIX}{pid}b", f"{PREFIX}v{pid}b", f"{subnet}.2")
    reap_stale()
    try:
        for h in (a, b):
            ip("netns", "add", h.name)
            ip("-n", h.name, "link", "set", "lo", "up")
        # Made in namespace a, its peer end moved to b: nothing is ever in the root namespace.
        ip("-n", a.name, "link", "add", a.veth, "type", "veth", "peer", "name", b.veth)
        ip("-n", a.name, "link", "set", b.veth, "netns", b.name)
        for h in (a, b):
            ip("-n", h.name, "addr", "add", f"{h.address}/24", "dev", h.veth)
            ip("-n", h.name, "link", "set", h.veth, "up")
        yield Link(a, b)
    finally:
        for h in (a, b):
            _delete(h.name)


FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<!-- {what} -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_only</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="two_hosts" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp_only</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>
{peers}
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="no_data_sharing_writer" is_default_profile="true">
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="no_data_sharing_reader" is_default_profile="true">
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>
  </profiles>
</dds>
"""

_PEER = "            <locator><udpv4><address>{}</address></udpv4></locator>"


def fastdds_profile(host: Host, other: Host, directory: Path) -> Path:
    """Write the Fast DDS XML profile of ``host`` (UDPv4 only, peers ``other`` and itself)."""
    path = directory / f"fastdds_{host.name}.xml"
    peers = "\n".join(_PEER.format(a) for a in (other.address, host.address))
    what = f"{host.name} ({host.address}): UDPv4 only, no shared memory; initial peers {other.address}"
    path.write_text(FASTDDS_PROFILE.format(what=what, peers=peers))
    return path


def dds_env(profile: Path, domain_id: int) -> dict[str, str]:
    """Environment additions of a ROS 2 process that uses ``profile`` on DDS domain ``domain_id``."""
    return {
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "ROS_STATIC_PEERS": "",
        "ROS_LOCALHOST_ONLY": "",  # unset: its deprecation warning otherwise
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),  # Fast DDS 2.x (Jazzy's 2.14)
        "FASTDDS_DEFAULT_PROFILES_FILE": str(profile),  # Fast DDS 3.x
        "RMW_FASTRTPS_USE_QOS_FROM_XML": "0",
    }


def dds_mappings(pid: int) -> tuple[bool, list[str]]:
    """Whether process ``pid`` has Fast DDS loaded, and the Fast DDS shared-memory segments it maps."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text().splitlines()
    except OSError:
        return False, []
    fastdds = any("libfastrtps" in line or "libfastdds" in line for line in maps)
    return fastdds, sorted({line.split(maxsplit=5)[5] for line in maps if "/dev/shm/fast" in line})
