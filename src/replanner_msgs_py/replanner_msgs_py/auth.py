"""Who sent a message, and whether it was heard before: replay windows and Ed25519 keys.

Every transmission carries its sender's sequence number; a :class:`ReplayGuard` accepts
each (sender, sequence) once, within a sliding window, so duplicates and replays are
dropped whatever their content. Signing (:class:`Signer`, :class:`Roster`) makes the
sender id believable: a key pair per UAV, one for the world and one for the operator,
made by ``replanner keys``; a node holds its own private key and everyone's public keys.
"""
from __future__ import annotations

import base64
import binascii
import hashlib
import json
import os
import tempfile
from collections import deque
from pathlib import Path

from .schema import InputError

WINDOW = 4096
"""Sequence numbers older than the newest minus this are refused outright."""


class ReplayGuard:
    """Accepts every (sender, sequence) pair once, within a window per sender."""

    def __init__(self, window: int = WINDOW):
        self.window = window
        self._newest: dict[int, int] = {}
        self._seen: dict[int, set] = {}
        self._order: dict[int, deque] = {}

    def fresh(self, sender: int, seq: int) -> bool:
        newest = self._newest.get(sender)
        seen = self._seen.setdefault(sender, set())
        if newest is not None and (seq <= newest - self.window or seq in seen):
            return False
        order = self._order.setdefault(sender, deque())
        seen.add(seq)
        order.append(seq)
        self._newest[sender] = seq if newest is None else max(newest, seq)
        while order and order[0] <= self._newest[sender] - self.window:
            seen.discard(order.popleft())
        return True


ROSTER_FORMAT = 'replanner.roster/1'


def member_name(sender: int) -> str:
    from .messages import OPERATOR, WORLD
    return {WORLD: 'world', OPERATOR: 'operator'}.get(sender, f'uav_{sender}')


class Signer:
    """One member's private key: signs the bytes of its transmissions. Key files are PEM
    (read with ``cryptography``); signing and checking use libsodium (PyNaCl), twice as
    fast as OpenSSL's Ed25519 here, which counts where every UAV checks every broadcast."""

    def __init__(self, private_key):
        from cryptography.hazmat.primitives.serialization import (Encoding, NoEncryption,
                                                                  PrivateFormat)
        from nacl.signing import SigningKey
        self._key = private_key
        self._sodium = SigningKey(private_key.private_bytes(Encoding.Raw, PrivateFormat.Raw,
                                                            NoEncryption()))

    @classmethod
    def load(cls, path) -> 'Signer':
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
        from cryptography.hazmat.primitives.serialization import load_pem_private_key
        try:
            key = load_pem_private_key(Path(path).read_bytes(), password=None)
        except (OSError, ValueError, TypeError) as error:
            raise InputError(str(path), f'not a private key: {error}') from None
        if not isinstance(key, Ed25519PrivateKey):
            raise InputError(str(path), 'not an Ed25519 private key')
        return cls(key)

    def sign(self, data: bytes) -> str:
        return base64.b64encode(self._sodium.sign(data).signature).decode()

    def public_hex(self) -> str:
        from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat
        return self._key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw).hex()


class Roster:
    """Every member's public key: checks who signed a transmission."""

    def __init__(self, public: dict[str, str], scenario: str = ''):
        from nacl.exceptions import CryptoError
        from nacl.signing import VerifyKey
        self.scenario = scenario
        self.fingerprint = hashlib.sha256(json.dumps(public, sort_keys=True).encode()).digest()
        """Names the set of keys: rosters with the same keys verify alike."""
        self._keys = {}
        for name, text in public.items():
            try:
                self._keys[name] = VerifyKey(bytes.fromhex(text))
            except (ValueError, TypeError, CryptoError) as error:
                raise InputError(f'roster.keys.{name}', f'not an Ed25519 public key: '
                                                        f'{error}') from None

    @classmethod
    def load(cls, path) -> 'Roster':
        from .schema import ignore_unknown, require
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as error:
            raise InputError(str(path), f'cannot read the roster: {error}') from None
        require(isinstance(data, dict) and data.get('format') == ROSTER_FORMAT,
                str(path), f'not a {ROSTER_FORMAT} document')
        data = ignore_unknown(data, {'format', 'scenario', 'keys'}, str(path))
        keys = data.get('keys')
        require(isinstance(keys, dict) and all(isinstance(v, str) for v in keys.values()),
                f'{path}: keys', 'expected a mapping of names to hex keys')
        return cls(keys, str(data.get('scenario', '')))

    def verify(self, sender: int, data: bytes, signature: str) -> None:
        from nacl.exceptions import CryptoError
        key = self._keys.get(member_name(sender))
        if key is None:
            raise InputError('message.sig', f'no key for sender {sender}')
        try:
            key.verify(data, base64.b64decode(signature, validate=True))
        except (CryptoError, ValueError, TypeError, binascii.Error):
            raise InputError('message.sig', 'wrong signature') from None


def make_keys(directory, n_uavs: int, scenario: str) -> Path:
    """A key pair per UAV, one for the world and one for the operator, in ``directory``:
    ``<name>.key`` (private, PEM, readable by the owner only) and ``roster.json`` (every
    public key). Returns the roster's path."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from cryptography.hazmat.primitives.serialization import (Encoding, NoEncryption,
                                                              PrivateFormat)

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    names = ['world', 'operator', *(f'uav_{u}' for u in range(n_uavs))]
    public = {}
    for name in names:
        key = Ed25519PrivateKey.generate()
        _write_atomic(directory / f'{name}.key',
                      key.private_bytes(Encoding.PEM, PrivateFormat.PKCS8, NoEncryption()),
                      0o600)
        public[name] = Signer(key).public_hex()
    roster = directory / 'roster.json'
    text = json.dumps({'format': ROSTER_FORMAT, 'scenario': scenario, 'keys': public},
                      indent=2)
    _write_atomic(roster, (text + '\n').encode(), 0o644)
    return roster


def _write_atomic(path: Path, data: bytes, mode: int) -> None:
    """A temporary sibling (created 0600, so a private key is never readable by others),
    renamed over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.', suffix='.tmp')
    try:
        with os.fdopen(fd, 'wb') as handle:
            handle.write(data)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
