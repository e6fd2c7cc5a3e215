"""MAVLink 2 message signing for a link.

The 32-byte secret key comes from ``--signing-key``:

* 64 hexadecimal digits are the key itself (as Mission Planner shows it);
* anything else is a passphrase, hashed the way MAVProxy's ``signing``
  module does it (``signing setup PASSPHRASE``): the SHA-256 digest of the
  passphrase's ASCII bytes.  MAVProxy takes one word (``args[0]``: anything
  after a space is dropped) and encodes it as ASCII, so a passphrase here
  must be one word of printable ASCII; one with a space or a non-ASCII
  character is refused (it would give another key than MAVProxy's).  A
  vehicle set up from MAVProxy with a passphrase therefore accepts this tool
  with the same passphrase.

With a key, every outgoing message is signed (pymavlink's signing, link id
per link, timestamps in 10 µs since 2015-01-01 as the specification asks),
and an incoming message that is unsigned, carries a wrong signature, or an
old timestamp (a replay) is rejected and counted, each kind on its own.
As MAVProxy does, the unsigned RADIO and RADIO_STATUS messages that SiK
telemetry radios insert themselves are let through.

The work-around: the signature is checked before the timestamp is believed.
pymavlink's own check, ``MAVLink.check_signature`` in the generated dialect
modules (``pymavlink/dialects/v20/ardupilotmega.py``, from the template in
``pymavlink/generator/mavgen_python.py``; checked in pymavlink 2.4.40 and 2.4.50),
stores the frame's timestamp as its stream's last one
(``self.signing.stream_timestamps[(link_id, srcSystem, srcComponent)] =
timestamp``) *before* it compares the HMAC-SHA-256 signature, and keeps it
when the signature is wrong.  One corrupt or forged frame with a far-future
timestamp and the vehicle's system and component id therefore makes every
later, correctly signed frame of the real vehicle fail the check
``timestamp <= stream_timestamps[stream_key]`` ("old timestamp"): the vehicle
is locked out until the forged timestamp has passed.
:meth:`LinkSigning.install` puts :meth:`LinkSigning.check_signature` in its
place on the link's own ``MAVLink`` object (``MAVLink.decode`` calls
``self.check_signature(msgbuf, srcSystem, srcComponent)``, so an instance
attribute takes precedence), which moves a stream's timestamp on only for a
correctly signed frame.  The rest of pymavlink's signing is used as it is:
``MAVLink.decode`` counts a failed check in ``signing.badsig_count`` and then
asks ``signing.allow_unsigned_callback`` (here :meth:`LinkSigning._allow_unsigned`,
which tells the rejections apart by that count) whether to accept the frame.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import struct
import threading
import time
from dataclasses import dataclass, field

from ..errors import SigningKeyError

# Seconds between 1970-01-01 and 2015-01-01, the signing epoch.
SIGNING_EPOCH_S = 1420070400
# Inserted unsigned by SiK radios (MAVLINK_MSG_ID_RADIO, MAVLINK_MSG_ID_RADIO_STATUS).
UNSIGNED_ALLOWED_IDS = frozenset({166, 109})
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


def check_passphrase(passphrase: str) -> str:
    """``passphrase`` if MAVProxy would hash it the same way: one word of
    ASCII (no whitespace); raises :class:`SigningKeyError` otherwise."""
    if not passphrase:
        raise SigningKeyError("the signing passphrase is empty")
    if any(c.isspace() for c in passphrase):
        raise SigningKeyError("--signing-key: the passphrase has a space in it; MAVProxy's `signing setup` uses "
                              "only the first word of its argument, so it would set up another key: use one "
                              "word (or the 32-byte key as 64 hexadecimal digits)")
    if not passphrase.isascii():
        raise SigningKeyError("--signing-key: the passphrase has a non-ASCII character; MAVProxy's `signing "
                              "setup` hashes it as ASCII and cannot take it: use one word of ASCII letters, "
                              "digits and punctuation (or the 32-byte key as 64 hexadecimal digits)")
    return passphrase


def passphrase_to_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase, as MAVProxy computes it:
    ``hashlib.sha256(passphrase.encode('ascii')).digest()`` of one word."""
    return hashlib.sha256(check_passphrase(passphrase).encode("ascii")).digest()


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
    text = text.strip()  # as MAVProxy's splitting of its command line does
    if _HEX_KEY.fullmatch(text):
        return SigningKey(bytes.fromhex(text), "hex")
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
    rejected_replay: int = 0  # correctly signed, but with an old timestamp

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_bad_signature + self.rejected_replay

    def describe(self) -> str:
        return (f"{self.accepted_signed} signed messages accepted, {self.rejected_unsigned} unsigned, "
                f"{self.rejected_bad_signature} wrongly signed and {self.rejected_replay} replayed rejected")


@dataclass
class LinkSigning:
    """Signing set up on one pymavlink ``MAVLink`` object, with counters."""

    key: SigningKey
    link_id: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _unsigned: int = 0
    _badsig: int = 0
    _allowed: int = 0
    _replay: int = 0
    _good: int = 0
    _seen_badsig: int = 0
    _last_failure: str | None = None  # why the last signed message failed: "signature" or "replay"
    _mav: object = field(default=None, repr=False)

    def install(self, mav) -> None:
        """Sign outgoing messages of ``mav`` and check incoming ones (with
        :meth:`check_signature` in place of pymavlink's
        ``MAVLink.check_signature``, on this object only: see the module
        docstring for the pymavlink behaviour it works around)."""
        s = mav.signing
        s.secret_key = self.key.key
        s.sign_outgoing = True
        s.link_id = int(self.link_id) & 0xFF
        s.timestamp = signing_timestamp()
        s.allow_unsigned_callback = self._allow_unsigned
        self._mav = mav
        mav.check_signature = lambda msgbuf, src_system, src_component: self.check_signature(
            mav, msgbuf, src_system, src_component)

    def check_signature(self, mav, msgbuf, src_system: int, src_component: int) -> bool:
        """The signature of a signed MAVLink 2 frame first, then its timestamp.

        Only a correctly signed message may move a stream's timestamp on
        (and the link's own); one that is signed correctly but not newer than
        its stream's last one (or, for a new stream, more than a minute older
        than the link's clock) is a replay.  The timestamp rules are
        pymavlink's (``MAVLink.check_signature`` in
        ``pymavlink/dialects/v20/ardupilotmega.py``); only the order differs:
        pymavlink stores the timestamp before it verifies the signature."""
        s = mav.signing
        h = hashlib.sha256()
        h.update(s.secret_key)
        h.update(bytes(msgbuf[:-6]))
        if not hmac.compare_digest(h.digest()[:6], bytes(msgbuf[-6:])):
            self._last_failure = "signature"
            return False
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], src_system, src_component)
        last = s.stream_timestamps.get(stream)
        if (timestamp <= last) if last is not None else (timestamp + 6000 * 1000 < s.timestamp):
            self._last_failure = "replay"
            return False
        s.stream_timestamps[stream] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        with self._lock:
            self._good += 1
        return True

    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        # pymavlink calls this for an unsigned message and for one whose
        # signature check failed (after counting it in badsig_count).
        with self._lock:
            failed_check = mav.signing.badsig_count > self._seen_badsig
            self._seen_badsig = mav.signing.badsig_count
            why, self._last_failure = self._last_failure, None
            if msg_id in UNSIGNED_ALLOWED_IDS and not failed_check:
                self._allowed += 1
                return True
            if failed_check and why == "replay":
                self._replay += 1
            elif failed_check:
                self._badsig += 1
            else:
                self._unsigned += 1
            return False

    def stats(self) -> SigningStats:
        with self._lock:
            return SigningStats(accepted_signed=self._good, rejected_unsigned=self._unsigned,
                                rejected_bad_signature=self._badsig, allowed_unsigned=self._allowed,
                                rejected_replay=self._replay)
