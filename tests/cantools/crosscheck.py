#!/usr/bin/env python3
"""Cross-check `rinsw decode --csv` against cantools on random frames.

Deliberate exclusions (counted apart, never as agreement):

* vw_pq.dbc, Motor_2: signals with SG_MUL_VAL_ entries naming a multiplexor marked `m` (no
  number) instead of `M`. cantools never decodes them (it only descends into signals marked
  `M`); rinsw follows SG_MUL_VAL_ and decodes the one the multiplexor's value selects, as the
  DBC says. Their rows are counted as "excluded" (see `orphan_multiplexed`).
* Signals that do not fit their message (counted as "unfit"). cantools' strict load refuses
  them and its strict=False codec cannot decode the message at all; rinsw warns with file:line
  and does not decode them. Both sides leave them out (see `without_unfit`).

Known semantic difference not hit by the corpus: cantools selects a multiplexed branch by the
multiplexor's *scaled* value (int(raw * factor + offset)); rinsw by its *raw* value, which is
what the mN numbers of a DBC are. A multiplexor with a factor other than 1 or an offset other
than 0 would show up here as missing/extra values.

Not compared at all, and said so in the output: DBCs cantools cannot load (listed, counted in
the summary line), messages of length 0 (no frame to send), multiplexor values no signal of the
DBC uses (cantools refuses such frames), and choice names (physical values only).

    python3 tests/cantools/crosscheck.py --rinsw target/release/rinsw --out WORKDIR \
        [--seed 1] [--frames 20] DBC_OR_DIR...

For every DBC (directories are searched recursively for `*.dbc`, sorted), every message gets
`--frames` random payloads (multiplexor fields set to values the DBC uses, so that cantools can
decode them). cantools decodes them (physical values, no choice names); the same frames go to
`rinsw decode --csv` as a candump -L log; both results are compared value by value.

A DBC loaded with strict=False may have overlapping signals, on which cantools' message codec
fails ("unpacking failed"). Such frames are decoded signal by signal instead, each signal with a
one-signal copy of the message, walking the multiplexing as cantools does so that only the
signals active for the frame's multiplexor values are expected (see `BySignal`). What
still cannot be decoded is counted as "refused frames", with the reasons in summary.json.

Exit status: 0 when no value differs, is missing or is extra and no frame's message name
differs; 1 otherwise; 2 on usage errors.
Writes WORKDIR/<name>.log (the frames), WORKDIR/<name>.csv / .stderr (what rinsw printed) and
WORKDIR/summary.json (all counts, per DBC too).

Only the standard library and cantools are used.
"""

import argparse
import copy
import csv
import io
import json
import math
import os
import random
import re
import subprocess
import sys
import time
from collections import Counter

try:
    import cantools
    from cantools.database.can import Message
except ImportError:  # pragma: no cover - environment problem, not a test result
    print("crosscheck: cantools is not installed (pip install cantools)", file=sys.stderr)
    sys.exit(2)

# Payload lengths a CAN FD frame can have.
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
# How many examples of each kind of difference are printed (over all DBCs).
EXAMPLES = 10
# Relative tolerance of the value comparison.
REL_TOL = 1e-6


# --------------------------------------------------------------------------------------------
# Bit layout


def sequential_bits(start, length, byte_order):
    """Positions (byte * 8 + bit, bit 0 = LSB of a byte) of a signal's bits, LSB first.

    Intel (little endian): the DBC start bit is the LSB and bits count up through the bytes.
    Motorola (big endian): the DBC start bit is the MSB in the "sawtooth" numbering (bit 7 of
    byte 0 is 7, bit 0 of byte 1 is 8); bits go down within a byte, then on to bit 7 of the
    next byte.
    """
    if byte_order == "little_endian":
        return list(range(start, start + length))
    bits = []
    pos = start
    for _ in range(length):
        bits.append(pos)
        pos = pos + 15 if pos % 8 == 0 else pos - 1
    bits.reverse()  # collected MSB first
    return bits


def fits(signal, length_bytes):
    """Does the signal lie entirely inside a payload of `length_bytes` bytes?"""
    if signal.length <= 0 or signal.start < 0:
        return False
    if signal.byte_order == "little_endian":
        return signal.start + signal.length <= length_bytes * 8
    # Motorola: the MSB's position counted from the start of the frame, then `length` bits on.
    msb = 8 * (signal.start // 8) + (7 - signal.start % 8)
    return msb + signal.length <= length_bytes * 8


def insert_raw(data, signal, raw):
    """Write the raw (unscaled) integer `raw` into the signal's bits of bytearray `data`."""
    raw &= (1 << signal.length) - 1  # two's complement for negative values
    for i, pos in enumerate(sequential_bits(signal.start, signal.length, signal.byte_order)):
        byte, bit = divmod(pos, 8)
        if (raw >> i) & 1:
            data[byte] |= 1 << bit
        else:
            data[byte] &= ~(1 << bit) & 0xFF


# --------------------------------------------------------------------------------------------
# Frames


def payload_length(msg):
    """(bytes on the wire, FD?) of a message: FD when flagged or longer than 8 bytes, and then
    padded up to the next valid CAN FD length."""
    if msg.is_fd or msg.length > 8:
        return next(n for n in FD_LENGTHS if n >= msg.length), True
    return msg.length, False


def mux_values(msg):
    """For each multiplexor of the message: the raw values worth drawing, sorted.

    The values are the multiplexer ids its signals use. A multiplexor without any multiplexed
    signal but with a value table (Tesla's style) falls back on the table's values: cantools
    refuses a frame whose multiplexor value is neither (message.py, `_create_codec`).
    """
    used = {}
    for s in msg.signals:
        if s.multiplexer_signal is not None and s.multiplexer_ids:
            used.setdefault(s.multiplexer_signal, set()).update(s.multiplexer_ids)
    out = {}
    for s in msg.signals:
        if not s.is_multiplexer:
            continue
        ids = used.get(s.name) or set((s.conversion.choices or {}).keys())
        if ids:
            out[s.name] = sorted(int(i) for i in ids)
    return out


def set_multiplexors(data, msg, values, rng, parent=None, parent_value=None):
    """Give every *active* multiplexor a value drawn from `values`, top down: a multiplexor that
    is itself multiplexed (extended multiplexing) is only set when its own multiplexor selects
    it, since inactive ones may share bits with the active branch."""
    for s in msg.signals:
        if not s.is_multiplexer or s.multiplexer_signal != parent:
            continue
        if parent is not None and parent_value not in (s.multiplexer_ids or ()):
            continue
        choices = values.get(s.name)
        if not choices:
            continue  # nothing selects on it: cantools decodes any value
        v = rng.choice(choices)
        insert_raw(data, s, v)
        set_multiplexors(data, msg, values, rng, s.name, v)


def frame_line(t_us, msg, data, fd):
    """One candump -L line."""
    ident = f"{msg.frame_id:08X}" if msg.is_extended_frame else f"{msg.frame_id:03X}"
    sep = "##1" if fd else "#"  # FD flags nibble 1 = BRS
    return f"({t_us // 1_000_000}.{t_us % 1_000_000:06d}) can0 {ident}{sep}{data.hex().upper()}"


# --------------------------------------------------------------------------------------------
# Values


def parse_ours(text):
    """A `value` cell of rinsw's CSV as a Python number (int when written as one)."""
    if text in ("nan", "inf", "-inf"):
        return float(text)
    try:
        return int(text)
    except ValueError:
        return float(text)


def same(a, b):
    """Both NaN, equal, or within REL_TOL of each other."""
    try:
        fa, fb = float(a), float(b)
    except (TypeError, ValueError, OverflowError):
        return a == b
    if math.isnan(fa) or math.isnan(fb):
        return math.isnan(fa) and math.isnan(fb)
    if a == b:  # exact, also for integers beyond 2**53
        return True
    if math.isinf(fa) or math.isinf(fb):
        return False
    return abs(fa - fb) <= REL_TOL * max(abs(fa), abs(fb))


# --------------------------------------------------------------------------------------------
# One DBC


def load(path):
    """(database, strict error or None, reason it cannot be loaded or None)."""
    try:
        return cantools.database.load_file(path, strict=True), None, None
    except Exception as e:  # cantools raises several types; any of them means "not strict"
        strict_error = one_line(e)
    try:
        return cantools.database.load_file(path, strict=False), strict_error, None
    except Exception as e:
        return None, strict_error, one_line(e)


def one_line(e):
    text = " ".join(str(e).split()) or type(e).__name__
    return text[:300]


def without_unfit(msg):
    """(message to decode with, names of the signals left out).

    Under strict=False cantools keeps signals that lie beyond the message, but then cannot
    decode the message at all ("unpacking failed"); rinsw drops them with a warning. Both
    skip them on purpose, so the comparison leaves them out and decodes the rest with a copy of
    the message without them. Signals multiplexed by a dropped multiplexor go with it.
    """
    unfit = {s.name for s in msg.signals if not fits(s, msg.length)}
    if not unfit:
        return msg, unfit
    grew = True
    while grew:
        grew = False
        for s in msg.signals:
            if s.name not in unfit and s.multiplexer_signal in unfit:
                unfit.add(s.name)
                grew = True
    kept = [s for s in msg.signals if s.name not in unfit]
    copy = Message(
        frame_id=msg.frame_id,
        name=msg.name,
        length=msg.length,
        signals=kept,
        is_extended_frame=msg.is_extended_frame,
        is_fd=msg.is_fd,
        strict=False,
    )
    return copy, unfit


ORPHAN = "multiplexed (SG_MUL_VAL_) by a signal not marked as a multiplexor"


def orphan_multiplexed(msg):
    """Names of the signals whose multiplexor, or one further up, is no multiplexor to cantools.

    Deliberate difference. vw_pq.dbc (Motor_2) marks its multiplexor `m` without a number
    instead of `M` and gives the multiplexed signals SG_MUL_VAL_ entries naming it. cantools
    then never decodes those signals (its codec tree only descends into signals marked `M`);
    rinsw follows SG_MUL_VAL_ and decodes the one the multiplexor's value selects, which is what
    the DBC says. Rows of these signals are counted as "excluded", not as "extra".
    """
    by_name = {s.name: s for s in msg.signals}
    out = set()
    for s in msg.signals:
        seen = set()
        cur = s
        while cur.multiplexer_signal is not None and cur.name not in seen:
            seen.add(cur.name)
            parent = by_name.get(cur.multiplexer_signal)
            if parent is None or not parent.is_multiplexer:
                out.add(s.name)
                break
            cur = parent
    return out


def codec_nodes(msg):
    """The signal groups cantools decodes in one go (the nodes of its codec tree, message.py
    `_create_codec`): the signals without multiplexor, and for every multiplexor and every
    multiplexer id the signals it selects."""
    nodes = [[s for s in msg.signals if s.multiplexer_signal is None]]
    for m in msg.signals:
        if not m.is_multiplexer:
            continue
        children = [s for s in msg.signals if s.multiplexer_signal == m.name]
        for i in sorted(mux_ids(msg, m)):
            nodes.append([s for s in children if i in (s.multiplexer_ids or ())])
    return nodes


def mux_ids(msg, mux):
    """The multiplexer ids cantools has a branch for: those of the signals the multiplexor
    selects, and the keys of its value table (message.py, `_create_codec`)."""
    ids = set((mux.conversion.choices or {}).keys())
    for s in msg.signals:
        if s.multiplexer_signal == mux.name and s.multiplexer_ids is not None:
            ids.update(s.multiplexer_ids)
    return {int(i) for i in ids}


def overlapping(msg):
    """Pairs "A/B" of signals that share a bit, have the same byte order and are decoded by
    cantools in one go. Any such pair makes its codec fail ("unpacking failed": the bitstruct
    format of that byte order gets longer than the payload); strict=True loads refuse them.
    An Intel and a Motorola signal sharing bits do not: cantools unpacks the two byte orders
    separately, so both are decoded, and compared, as usual."""
    pairs = []
    for node in codec_nodes(msg):
        bits = [
            (s.name, s.byte_order, set(sequential_bits(s.start, s.length, s.byte_order)))
            for s in node
        ]
        for i, (a, order_a, bits_a) in enumerate(bits):
            for b, order_b, bits_b in bits[i + 1:]:
                if order_a == order_b and bits_a & bits_b:
                    pairs.append(f"{a}/{b}")
    return sorted(set(pairs))


class BySignal:
    """Decodes a message signal by signal with cantools, for messages whose overlapping
    signals make cantools' own decoder fail.

    Every signal gets a one-signal copy of the message (the signal without its multiplexing
    attributes), so cantools itself unpacks and scales each value. The multiplexing is walked
    as `Message._decode` walks it: the signals without multiplexor, then for every multiplexor
    the branch its *scaled* value selects (`Message._get_mux_number`), recursively.
    """

    def __init__(self, msg):
        self.singles = {}
        for s in msg.signals:
            alone = copy.copy(s)
            alone.is_multiplexer = False
            alone.multiplexer_ids = None
            alone.multiplexer_signal = None
            self.singles[s.name] = Message(
                frame_id=msg.frame_id,
                name=msg.name,
                length=msg.length,
                signals=[alone],
                is_extended_frame=msg.is_extended_frame,
                is_fd=msg.is_fd,
                strict=False,
            )
        self.children = {}  # multiplexor (None: none) -> signals, in the message's order
        for s in msg.signals:
            self.children.setdefault(s.multiplexer_signal, []).append(s)
        self.ids = {s.name: mux_ids(msg, s) for s in msg.signals if s.is_multiplexer}

    def decode(self, data, allow_excess):
        """{signal: physical value}; raises ValueError with the reason it cannot."""
        out = {}
        self._walk(None, None, data, allow_excess, out)
        return out

    def _walk(self, parent, mux_id, data, allow_excess, out):
        for s in self.children.get(parent, []):
            if mux_id is not None and mux_id not in (s.multiplexer_ids or ()):
                continue
            try:
                value = self.singles[s.name].decode(
                    data, decode_choices=False, scaling=True, allow_excess=allow_excess
                )[s.name]
            except Exception as e:
                raise ValueError(f"{s.name} alone: {one_line(e)}") from None
            out[s.name] = value
            ids = self.ids.get(s.name)
            if not ids:
                continue  # no branches: cantools does not select on it
            mux = int(value)
            if mux not in ids:
                raise ValueError(
                    f"{s.name}: expected multiplexer id {sorted(ids)}, but got {mux}"
                )
            self._walk(s.name, mux, data, allow_excess, out)


def new_counts():
    return {
        "messages": 0,
        "frames": 0,
        "values": 0,
        "mismatches": 0,
        "missing": 0,
        "extra": 0,
        "name_mismatches": 0,
        "unfit": 0,
        "refused_frames": 0,
        "by_signal_frames": 0,
        "excluded": 0,
    }


class Checker:
    def __init__(self, rinsw, out, seed, frames):
        self.rinsw = rinsw
        self.out = out
        self.seed = seed
        self.frames = frames
        self.total = new_counts()
        self.dbcs = 0
        self.not_loadable = []  # (path, reason)
        self.per_dbc = {}
        self.examples = {"mismatch": [], "missing": [], "extra": [], "name": [], "refused": []}

    def example(self, kind, text):
        if len(self.examples[kind]) < EXAMPLES:
            self.examples[kind].append(text)
            print(f"  {kind}: {text}")

    def check(self, path, key, name):
        """Cross-check one DBC. `key` seeds its random numbers, `name` names its files."""
        self.dbcs += 1
        n = new_counts()
        info = {"path": path, "counts": n}
        self.per_dbc[key] = info
        db, strict_error, fatal = load(path)
        info["strict_error"] = strict_error
        if db is None:
            info["cantools"] = "cannot load"
            info["error"] = fatal
            self.not_loadable.append((path, fatal))
            print(f"{path}: cantools cannot load it: {fatal}")
            return
        info["cantools"] = "strict" if strict_error is None else "strict=False"

        rng = random.Random(f"{self.seed}:{key}")
        frames = []  # (t_us, message, payload, FD?, {signal: cantools value}, unfit names)
        refused = Counter()
        overlaps = {}  # message -> its overlapping signals, for the messages decoded by signal
        t = 0
        for msg in db.messages:
            if msg.length == 0:
                continue  # VECTOR__INDEPENDENT_SIG_MSG and the like: no frame to send
            dec, unfit = without_unfit(msg)
            if unfit and strict_error is None:
                # strict=True guarantees that signals fit; anything else is a bug here.
                raise AssertionError(f"{path}: {msg.name}: unfit signals under strict=True")
            n["unfit"] += len(unfit)
            n["messages"] += 1
            wire, fd = payload_length(msg)
            values = mux_values(dec)
            # Overlapping signals (strict=False only) make cantools' codec fail: decode those
            # messages signal by signal (see `BySignal`).
            pairs = overlapping(dec) if strict_error is not None else []
            by_signal = BySignal(dec) if pairs else None
            if pairs:
                overlaps[msg.name] = ", ".join(pairs)
            for _ in range(self.frames):
                data = bytearray(rng.randbytes(wire))
                set_multiplexors(data, dec, values, rng)
                try:
                    decoded = dec.decode(
                        bytes(data),
                        decode_choices=False,
                        scaling=True,
                        allow_excess=wire > msg.length,
                    )
                except Exception as e:
                    reason = one_line(e)
                    if by_signal is not None and reason == "unpacking failed":
                        try:
                            decoded = by_signal.decode(bytes(data), wire > msg.length)
                            reason = None
                            n["by_signal_frames"] += 1
                        except ValueError as e2:
                            reason = f"decoded signal by signal: {e2}"
                    if reason is not None:
                        refused[reason] += 1
                        n["refused_frames"] += 1
                        self.example(
                            "refused", f"{path} {msg.name} {data.hex().upper()}: {reason}"
                        )
                        continue
                t += 1000  # frame number n at n * 1 ms
                frames.append((t, msg, bytes(data), fd, decoded, unfit))
        n["frames"] = len(frames)
        if refused:
            info["refused"] = dict(refused)
        if overlaps:
            info["overlapping_signals"] = overlaps

        log = os.path.join(self.out, name + ".log")
        with open(log, "w") as f:
            for t_us, msg, data, fd, _, _ in frames:
                f.write(frame_line(t_us, msg, data, fd) + "\n")

        rows, rc, stderr = self.run_rinsw(log, path, name)
        info["rinsw_exit"] = rc
        info["rinsw_stderr"] = stderr.splitlines()[:20]
        tally = {k: Counter() for k in ("mismatches", "missing", "extra", "excluded")}
        self.compare(path, frames, rows, n, tally)
        for k, c in tally.items():
            if c:  # the 30 commonest per kind, for whoever fixes them
                info[f"{k}_by_signal"] = dict(c.most_common(30))

        for k in self.total:
            self.total[k] += n[k]
        bad = n["mismatches"] + n["missing"] + n["extra"] + n["name_mismatches"]
        status = "ok" if bad == 0 else "DIFFERS"
        extra_info = "" if strict_error is None else f" (loaded with strict=False: {strict_error})"
        print(
            f"{path}: {status}: {n['messages']} messages, {n['frames']} frames, "
            f"{n['values']} values, {n['mismatches']} mismatches, {n['missing']} missing, "
            f"{n['extra']} extra, {n['name_mismatches']} message-name mismatches, "
            f"{n['unfit']} unfit, {n['refused_frames']} refused, "
            f"{n['by_signal_frames']} decoded signal by signal{extra_info}"
        )
        if bad or rc != 0:
            for line in stderr.splitlines()[:6]:
                print(f"    rinsw: {line}")

    def run_rinsw(self, log, dbc, name):
        """rinsw's rows keyed by time stamp (µs) then signal: {t: {signal: [(message, value)]}}."""
        try:
            p = subprocess.run(
                [self.rinsw, "decode", log, "--dbc", dbc, "--csv"],
                capture_output=True,
                text=True,
            )
        except OSError as e:  # e.g. the binary was removed by a rebuild: no result at all
            print(f"crosscheck: cannot run {self.rinsw}: {e}", file=sys.stderr)
            sys.exit(2)
        with open(os.path.join(self.out, name + ".csv"), "w") as f:
            f.write(p.stdout)
        with open(os.path.join(self.out, name + ".stderr"), "w") as f:
            f.write(p.stderr)
        rows = {}
        reader = csv.DictReader(io.StringIO(p.stdout))
        for r in reader:
            sec, _, frac = r["t"].partition(".")
            t_us = int(sec) * 1_000_000 + int((frac + "000000")[:6])
            rows.setdefault(t_us, {}).setdefault(r["signal"], []).append((r["message"], r["value"]))
        return rows, p.returncode, p.stderr

    def compare(self, path, frames, rows, n, tally):
        orphans = {}  # message name -> signals multiplexed by a non-multiplexor
        for t_us, msg, data, _, decoded, unfit in frames:
            ours = rows.pop(t_us, {})
            if msg.name not in orphans:
                orphans[msg.name] = orphan_multiplexed(msg)
            names = {m for got in ours.values() for m, _ in got}
            if names and names != {msg.name}:
                n["name_mismatches"] += 1
                self.example(
                    "name",
                    f"{path} {msg.name} t={t_us / 1e6:.3f}: cantools '{msg.name}', "
                    f"ours {sorted(names)}",
                )
            for sig, want in decoded.items():
                got = ours.pop(sig, None)
                if got is None:
                    n["missing"] += 1
                    tally["missing"][f"{msg.name}.{sig}"] += 1
                    self.example(
                        "missing",
                        f"{path} {msg.name}.{sig} {data.hex().upper()}: cantools {want!r}",
                    )
                    continue
                n["values"] += 1
                value = got[0][1]
                try:
                    ok = same(want, parse_ours(value))
                except ValueError:
                    ok = False
                if not ok:
                    n["mismatches"] += 1
                    tally["mismatches"][f"{msg.name}.{sig}"] += 1
                    self.example(
                        "mismatch",
                        f"{path} {msg.name}.{sig} {data.hex().upper()}: "
                        f"cantools {want!r}, ours {value}",
                    )
                for _, dup in got[1:]:  # the same signal twice in one frame
                    n["extra"] += 1
                    tally["extra"][f"{msg.name}.{sig}"] += 1
                    self.example("extra", f"{path} {msg.name}.{sig}: repeated, ours {dup}")
            for sig, got in ours.items():
                if sig in unfit:
                    continue  # left out on purpose (see `without_unfit`)
                if sig in orphans[msg.name]:
                    # On purpose: see `orphan_multiplexed`.
                    n["excluded"] += len(got)
                    tally["excluded"][f"{msg.name}.{sig}: {ORPHAN}"] += len(got)
                    continue
                n["extra"] += len(got)
                tally["extra"][f"{msg.name}.{sig}"] += len(got)
                self.example(
                    "extra",
                    f"{path} {msg.name}.{sig} {data.hex().upper()}: ours {got[0][1]}, "
                    f"not decoded by cantools",
                )
        for t_us, ours in rows.items():  # rows at a time stamp we never wrote
            for sig, got in ours.items():
                n["extra"] += len(got)
                self.example("extra", f"{path} t={t_us} {sig}: ours {got[0][1]}, no such frame")


# --------------------------------------------------------------------------------------------
# Command line


def dbc_files(args_paths):
    """(path, key, safe name) of every DBC to check, in a deterministic order."""
    out = []
    for p in args_paths:
        if os.path.isdir(p):
            found = []
            for root, dirs, files in os.walk(p):
                dirs.sort()
                for f in files:
                    if f.lower().endswith(".dbc"):
                        found.append(os.path.join(root, f))
            for f in sorted(found):
                out.append((f, os.path.relpath(f, p).replace(os.sep, "/")))
        else:
            out.append((p, os.path.basename(p)))
    seen = set()
    result = []
    for path, key in out:
        base = re.sub(r"[^A-Za-z0-9._-]", "_", key[:-4] if key.lower().endswith(".dbc") else key)
        base = base.replace("/", "__")
        name, i = base, 1
        while name in seen:
            i += 1
            name = f"{base}_{i}"
        seen.add(name)
        result.append((path, key, name))
    return result


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rinsw", required=True, help="the rinsw binary")
    ap.add_argument("--out", required=True, help="work directory for logs and summary.json")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--frames", type=int, default=20, help="random frames per message")
    ap.add_argument("paths", nargs="+", metavar="DBC_OR_DIR")
    a = ap.parse_args()  # exits with status 2 on usage errors
    if not (os.path.isfile(a.rinsw) and os.access(a.rinsw, os.X_OK)):
        ap.error(f"--rinsw {a.rinsw}: not an executable file")
    for p in a.paths:
        if not os.path.exists(p):
            ap.error(f"{p}: no such file or directory")
    if a.frames < 1:
        ap.error("--frames must be at least 1")
    files = dbc_files(a.paths)
    if not files:
        ap.error("no *.dbc found")
    os.makedirs(a.out, exist_ok=True)

    started = time.monotonic()
    c = Checker(a.rinsw, a.out, a.seed, a.frames)
    for path, key, name in files:
        c.check(path, key, name)
    seconds = time.monotonic() - started

    tot = c.total
    if tot["excluded"]:
        where = {k: v["counts"]["excluded"] for k, v in c.per_dbc.items()
                 if v["counts"]["excluded"]}
        print(f"deliberately excluded values: {tot['excluded']} ({ORPHAN}: {where})")
    if tot["by_signal_frames"]:
        where = {k: len(v["overlapping_signals"]) for k, v in c.per_dbc.items()
                 if v.get("overlapping_signals")}
        print(
            f"decoded signal by signal (overlapping signals): {tot['by_signal_frames']} frames "
            f"of {sum(where.values())} messages in {len(where)} DBCs (messages per DBC: {where})"
        )
    if tot["refused_frames"]:
        reasons = Counter()
        for v in c.per_dbc.values():
            reasons.update(v.get("refused", {}))
        print(f"refused frames: {tot['refused_frames']} ({dict(reasons.most_common())})")
    if tot["name_mismatches"]:
        print(f"message-name mismatches: {tot['name_mismatches']} frames")
    print(
        f"cantools cross-check: DBCs {c.dbcs} ({len(c.not_loadable)} not loadable by cantools), "
        f"messages {tot['messages']}, frames {tot['frames']}, values {tot['values']}, "
        f"mismatches {tot['mismatches']}, missing {tot['missing']}, extra {tot['extra']}, "
        f"name mismatches {tot['name_mismatches']}, unfit {tot['unfit']}, "
        f"refused frames {tot['refused_frames']}"
    )
    summary = {
        "cantools_version": cantools.__version__,
        "seed": a.seed,
        "frames_per_message": a.frames,
        "seconds": round(seconds, 2),
        "dbcs": c.dbcs,
        "not_loadable": [{"path": p, "reason": r} for p, r in c.not_loadable],
        **tot,
        "examples": c.examples,
        "per_dbc": c.per_dbc,
    }
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    ok = all(tot[k] == 0 for k in ("mismatches", "missing", "extra", "name_mismatches"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
