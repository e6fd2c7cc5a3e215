"""MAVLink 2 message signing for a link.

The 32-byte secret key comes from ``--signing-key``:

* 64 hexadecimal digits are the key itself (as Mission Planner shows it);
* anything else is a passphrase, hashed the way MAVProxy's ``signing``
  module does it (``signing setup PASSPHRASE``): the SHA-256 digest of the
  passphrase's bytes.  A vehicle set up from MAVProxy with a passphrase
  therefore accepts this tool with the same passphrase.

With a key, every outgoing message is signed (pymavlink's signing, link id
per link, timestamps in 10 µs since 2015-01-01 as the specification asks),
and an incoming message that is unsigned or carries a wrong signature (or an
old timestamp, i.e. a replay) is rejected and counted.  As MAVProxy does, the
unsigned RADIO and RADIO_STATUS messages that SiK telemetry radios insert
themselves are let through.
"""

from __future__ import annotations

import hashlib
import re
import threading
import time
from dataclasses import dataclass, field

from .errors import SigningKeyError

# Seconds between 1970-01-01 and 2015-01-01, the signing epoch.
SIGNING_EPOCH_S = 1420070400
# Inserted unsigned by SiK radios (MAVLINK_MSG_ID_RADIO, MAVLINK_MSG_ID_RADIO_STATUS).
UNSIGNED_ALLOWED_IDS = frozenset({166, 109})
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


def passphrase_to_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase, as MAVProxy computes it (SHA-256)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


@dataclass(frozen=True, repr=False)
class SigningKey:
    """A 32-byte MAVLink 2 secret key; ``source`` is ``"passphrase"`` or ``"hex"``."""

    key: bytes
    source: str

    def __post_init__(self):
        if len(self.key) != 32:
            raise SigningKeyError(f"a MAVLink 2 signing key has 32 bytes, this one {len(self.key)}")

    @property
    def fingerprint(self) -> str:
        """Eight hex digits that tell keys apart in logs without showing them."""
        return hashlib.sha256(b"uavmission-fingerprint" + self.key).hexdigest()[:8]

    def __repr__(self) -> str:  # never the key itself
        return f"SigningKey(source={self.source!r}, fingerprint={self.fingerprint!r})"


def parse_signing_key(text: str) -> SigningKey:
    """``--signing-key``: 64 hex digits are the key, anything else a passphrase."""
    if not isinstance(text, str) or not text.strip():
        raise SigningKeyError("--signing-key is empty; give a passphrase (as for MAVProxy's `signing setup`) "
                              "or the 32-byte key as 64 hexadecimal digits")
    if _HEX_KEY.fullmatch(text.strip()):
        return SigningKey(bytes.fromhex(text.strip()), "hex")
    return SigningKey(passphrase_to_key(text), "passphrase")


def signing_timestamp(now_s: float | None = None) -> int:
    """The signing timestamp for the wall clock time ``now_s`` (10 µs units since 2015)."""
    now_s = time.time() if now_s is None else now_s
    return int(max(now_s - SIGNING_EPOCH_S, 0.0) * 100_000)


@dataclass(frozen=True)
class SigningStats:
    """What a link's signing let in and kept out."""

    accepted_signed: int = 0
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    allowed_unsigned: int = 0

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_bad_signature

    def describe(self) -> str:
        return (f"{self.accepted_signed} signed messages accepted, {self.rejected_unsigned} unsigned and "
                f"{self.rejected_bad_signature} wrongly signed rejected")


@dataclass
class LinkSigning:
    """Signing set up on one pymavlink ``MAVLink`` object, with counters."""

    key: SigningKey
    link_id: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _unsigned: int = 0
    _badsig: int = 0
    _allowed: int = 0
    _seen_badsig: int = 0
    _mav: object = field(default=None, repr=False)

    def install(self, mav) -> None:
        """Sign outgoing messages of ``mav`` and check incoming ones."""
        s = mav.signing
        s.secret_key = self.key.key
        s.sign_outgoing = True
        s.link_id = int(self.link_id) & 0xFF
        s.timestamp = signing_timestamp()
        s.allow_unsigned_callback = self._allow_unsigned
        self._mav = mav

    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        # pymavlink calls this for an unsigned message and for one whose
        # signature failed (after counting it in badsig_count).
        with self._lock:
            bad = mav.signing.badsig_count > self._seen_badsig
            self._seen_badsig = mav.signing.badsig_count
            if msg_id in UNSIGNED_ALLOWED_IDS and not bad:
                self._allowed += 1
                return True
            if bad:
                self._badsig += 1
            else:
                self._unsigned += 1
            return False

    def stats(self) -> SigningStats:
        good = getattr(getattr(self._mav, "signing", None), "goodsig_count", 0)
        with self._lock:
            return SigningStats(accepted_signed=good, rejected_unsigned=self._unsigned,
                                rejected_bad_signature=self._badsig, allowed_unsigned=self._allowed)
