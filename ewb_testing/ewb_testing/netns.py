"""A node behind a lossy or partitioned network link: a network namespace joined to this one
by a veth pair, with nftables rules on its way out (needs root, iproute2 and nftables).

Nodes inside reach the outside over UDPv4 - the namespace has its own interfaces, so Fast DDS
takes its peers there for another host and shared memory is not used - each side naming the
other as its static peer. ``loss(0.3)`` drops 30 % of the datagrams leaving the namespace
(the kernel's ``numgen random``), ``partition()`` all of them, ``heal()`` none.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from typing import Any

__all__ = ['LossyLink', 'LinkUnavailable']


class LinkUnavailable(RuntimeError):
    """This machine cannot make the link (not root, no iproute2 or nftables)."""


class LossyLink:
    def __init__(self, tag: int | None = None) -> None:
        if os.geteuid() != 0 or not shutil.which('ip') or not shutil.which('nft'):
            raise LinkUnavailable('needs root, iproute2 and nftables')
        tag = os.getpid() % 10000 if tag is None else tag
        self.ns, self.host_if, self.ns_if = f'ewbns{tag}', f'ewbh{tag}', f'ewbn{tag}'
        subnet = f'10.{200 + tag % 50}.{tag % 250}'
        self.host_ip, self.ns_ip = f'{subnet}.1', f'{subnet}.2'
        self._up = False

    def _sh(self, *cmd: str) -> None:
        r = subprocess.run(cmd, capture_output=True, timeout=30)
        if r.returncode:
            raise LinkUnavailable(f'{" ".join(cmd)}: {r.stderr.decode().strip()}')

    def _inside(self, *cmd: str) -> None:
        self._sh('ip', 'netns', 'exec', self.ns, *cmd)

    def __enter__(self) -> 'LossyLink':
        self._sh('ip', 'netns', 'add', self.ns)
        self._up = True
        try:
            self._sh('ip', 'link', 'add', self.host_if, 'type', 'veth', 'peer', 'name',
                     self.ns_if)
            self._sh('ip', 'link', 'set', self.ns_if, 'netns', self.ns)
            self._sh('ip', 'addr', 'add', f'{self.host_ip}/24', 'dev', self.host_if)
            self._sh('ip', 'link', 'set', self.host_if, 'up')
            self._inside('ip', 'addr', 'add', f'{self.ns_ip}/24', 'dev', self.ns_if)
            self._inside('ip', 'link', 'set', self.ns_if, 'up')
            self._inside('ip', 'link', 'set', 'lo', 'up')
            self._inside('nft', 'add', 'table', 'inet', 'ewb')
            self._inside('nft', 'add', 'chain', 'inet', 'ewb', 'out',
                         '{ type filter hook output priority 0 ; }')
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._up:
            subprocess.run(['ip', 'netns', 'del', self.ns], capture_output=True, timeout=30)
            subprocess.run(['ip', 'link', 'del', self.host_if], capture_output=True, timeout=30)
            self._up = False

    @property
    def prefix(self) -> list[str]:
        """What a command inside the namespace starts with."""
        return ['ip', 'netns', 'exec', self.ns]

    @property
    def env_inside(self) -> dict[str, str]:
        return {'ROS_STATIC_PEERS': self.host_ip}

    @property
    def env_outside(self) -> dict[str, str]:
        return {'ROS_STATIC_PEERS': self.ns_ip}

    def loss(self, share: float) -> None:
        """Drop ``share`` (0..1, in tenths) of the UDP datagrams leaving the namespace."""
        tenths = int(round(10 * share))
        self.heal()
        if tenths:
            self._inside('nft', 'add', 'rule', 'inet', 'ewb', 'out', 'meta', 'l4proto', 'udp',
                         'numgen', 'random', 'mod', '10', '<', str(tenths), 'drop')

    def partition(self) -> None:
        self.heal()
        self._inside('nft', 'add', 'rule', 'inet', 'ewb', 'out', 'drop')

    def heal(self) -> None:
        self._inside('nft', 'flush', 'chain', 'inet', 'ewb', 'out')
