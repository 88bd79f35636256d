#!/usr/bin/env python3
"""Check a TRC or .mot file the way OpenSim and Pose2Sim read them.

    python3 tests/opensim_check.py trc FILE.trc
    python3 tests/opensim_check.py mot FILE.mot

STA_CHECK_NO_PANDAS=1 uses the pandas stand-in even where pandas is installed.

Prints one JSON object describing what the readers saw and exits 0, or
prints the first rule broken and exits 1. Used by tests/outputs.rs.

The rules are re-expressions, in this file's own code, of:
- OpenSim's TRCFileAdapter::extendRead and FileAdapter::tokenize/getNextLine
  (opensim-core, OpenSim/Common/TRCFileAdapter.cpp, FileAdapter.cpp): the
  header lines and keys, per-marker labels, X/Y/Z labels, rows of exactly
  2 + 3 * NumMarkers fields with empty fields read as NaN;
- Pose2Sim's common.read_trc (perfanalytics/pose2sim, Pose2Sim/common.py):
  marker names from line 4, pandas.read_csv(sep="\\t", skiprows=4), the first
  two columns frame and time, "Unnamed" columns dropped, three columns per
  marker. With pandas installed the real pandas parser is used; without it,
  a stand-in applies the pandas rules this file shape depends on;
- OpenSim's Storage::parseHeaders and Storage(fileName) (nRows, nColumns,
  endheader, exactly nRows rows of nColumns numbers) and
  DelimFileAdapter::extendRead (the endheader line, no header line that looks
  like data, a "time" label first, every row as long as the labels).
"""

import json
import math
import os
import re
import sys

TRC_KEYS = ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
            "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames"]
# Units OpenSim's Units class converts (anything else gives NaN factors).
OPENSIM_UNITS = {"m", "mm", "cm", "meters", "millimeters", "centimeters"}


class Broken(Exception):
    pass


def tokenize(line, delims):
    """FileAdapter::tokenize: split at every delimiter, keep empty tokens,
    trim each; the piece after the last delimiter only when non-empty."""
    tokens, start = [], 0
    for i, ch in enumerate(line):
        if ch in delims:
            tokens.append(line[start:i].strip(" \t"))
            start = i + 1
    if len(line) > start:
        tokens.append(line[start:].strip(" \t"))
    return tokens


class Lines:
    def __init__(self, text):
        self.lines = text.split("\n")
        if self.lines and self.lines[-1] == "":
            self.lines.pop()
        self.i = 0

    def getline(self):
        if self.i >= len(self.lines):
            return None
        line = self.lines[self.i]
        self.i += 1
        return line

    def next_tokens(self, delims):
        """FileAdapter::getNextLine: one line, CR dropped, tokens or []."""
        line = self.getline()
        if line is None:
            return None
        if line.endswith("\r"):
            line = line[:-1]
        return tokenize(line, delims)


def stod(s, what):
    try:
        return float(s)
    except ValueError:
        raise Broken(f"{what}: {s!r} is not a number")


def opensim_trc(text):
    src = Lines(text)
    header = src.getline()
    if header is None or not tokenize(header, " \t\r") or tokenize(header, " \t\r")[0] != "PathFileType":
        raise Broken("line 1 must start with PathFileType")
    keys = [k for k in (src.next_tokens("\t\r") or []) if k]
    if keys != TRC_KEYS:
        raise Broken(f"line 2: metadata keys {keys}, expected {TRC_KEYS}")
    values = [v for v in (src.next_tokens("\t\r") or []) if v]
    if len(values) != len(keys):
        raise Broken(f"line 3: {len(values)} metadata values for {len(keys)} keys")
    meta = dict(zip(keys, values))
    n_markers = int(meta["NumMarkers"])
    labels = [c for c in (src.next_tokens("\t\r") or []) if c]
    if len(labels) != n_markers + 2:
        raise Broken(f"line 4: {len(labels)} labels, expected NumMarkers + 2 = {n_markers + 2}")
    if labels[0] != "Frame#" or labels[1] != "Time":
        raise Broken(f"line 4 must start with Frame# and Time, not {labels[:2]}")
    markers = labels[2:]
    xyz = [c for c in (src.next_tokens("\t\r") or []) if c]
    for i in range(1, n_markers + 1):
        for j, letter in enumerate("XYZ"):
            k = (i - 1) * 3 + j
            if k >= len(xyz) or xyz[k] != f"{letter}{i}":
                raise Broken(f"line 5: label {k + 1} should be {letter}{i}")
    row = src.next_tokens("\t\r")
    while row is not None and (not row or not row[0]):
        row = src.next_tokens("\t\r")
    if row is None:
        raise Broken("no data rows")
    expected = 3 * n_markers + 2
    times, frames, data = [], [], []
    line_no = src.i
    while row:
        if len(row) != expected:
            raise Broken(f"line {line_no}: {len(row)} fields, expected {expected} (RowLengthMismatch)")
        values = []
        for m in range(n_markers):
            c = row[2 + 3 * m: 5 + 3 * m]
            if any(not v for v in c):
                values.append(None)
            else:
                values.append([stod(v, f"line {line_no}") for v in c])
        frames.append(int(stod(row[0], f"line {line_no} frame")))
        times.append(stod(row[1], f"line {line_no} time"))
        data.append(values)
        row = src.next_tokens("\t\r")
        line_no = src.i
    # What OpenSim's tools then rely on.
    if meta["Units"] not in OPENSIM_UNITS:
        raise Broken(f"Units {meta['Units']!r}: OpenSim converts only {sorted(OPENSIM_UNITS)}")
    rate = stod(meta["DataRate"], "DataRate")
    if not (math.isfinite(rate) and rate > 0):
        raise Broken(f"DataRate {rate} must be positive")
    if int(meta["NumFrames"]) != len(times):
        raise Broken(f"NumFrames {meta['NumFrames']} but {len(times)} rows")
    for k in range(1, len(times)):
        if not times[k] > times[k - 1]:
            raise Broken(f"time does not increase at row {k + 1}")
    for v in (x for f in data for m in f if m for x in m):
        if not math.isfinite(v):
            raise Broken(f"a non-finite coordinate {v}")
    # Exact times: row k at (Frame# - 1) / DataRate to the last bit a double holds.
    worst = max(abs(t - (f - 1) / rate) for t, f in zip(times, frames))
    steps = sorted({round(times[k] - times[k - 1], 12) for k in range(1, len(times))})
    return {
        "units": meta["Units"],
        "rate": rate,
        "markers": markers,
        "frames": len(times),
        "missing_rows": [frames[k] for k, f in enumerate(data) if all(m is None for m in f)],
        "partly_missing_rows": [frames[k] for k, f in enumerate(data)
                                if any(m is None for m in f) and not all(m is None for m in f)],
        "time_error": worst,
        "distinct_steps": len(steps),
        "first": data[0],
    }


def read_csv_like_pandas(lines, skiprows):
    """The parts of pandas.read_csv(sep='\\t', skiprows=N) this layout uses:
    the first kept line names the columns (empty names become 'Unnamed: i'),
    blank lines are skipped, a row with more fields than names is an error,
    a shorter row is padded with NaN, empty fields are NaN."""
    rows = [l.rstrip("\r") for l in lines[skiprows:]]
    names = rows[0].split("\t")
    names = [n if n else f"Unnamed: {i}" for i, n in enumerate(names)]
    table = []
    for k, r in enumerate(rows[1:]):
        if r == "":
            continue
        f = r.split("\t")
        if len(f) > len(names):
            raise Broken(f"pandas: expected {len(names)} fields in line {skiprows + k + 2}, saw {len(f)}")
        f += [""] * (len(names) - len(f))
        table.append([float(v) if v != "" else float("nan") for v in f])
    return names, table


def pose2sim_trc(path):
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    lines = text.split("\n")
    header = lines[:5]
    markers = [m.strip() for m in header[3].split("\t")[2::3] if m.strip()]
    try:
        if os.environ.get("STA_CHECK_NO_PANDAS"):
            raise ImportError("the stand-in was asked for")
        import pandas as pd
        df = pd.read_csv(path, sep="\t", skiprows=4, encoding="utf-8")
        frames = [int(v) for v in df.iloc[:, 0]]
        times = [float(v) for v in df.iloc[:, 1]]
        data = df.drop(df.columns[[0, 1]], axis=1)
        data = data.loc[:, ~data.columns.str.startswith("Unnamed")]
        if data.shape[1] != 3 * len(markers):
            raise Broken(f"Pose2Sim: {data.shape[1]} coordinate columns for {len(markers)} markers")
        values = data.to_numpy().tolist()
        parser = f"pandas {pd.__version__}"
    except ImportError:
        names, table = read_csv_like_pandas(lines, 4)
        keep = [i for i, n in enumerate(names) if i >= 2 and not n.startswith("Unnamed")]
        if len(keep) != 3 * len(markers):
            raise Broken(f"Pose2Sim: {len(keep)} coordinate columns for {len(markers)} markers")
        frames = [int(r[0]) for r in table]
        times = [r[1] for r in table]
        values = [[r[i] for i in keep] for r in table]
        parser = "pandas rules (pandas not installed)"
    nan_rows = [frames[k] for k, r in enumerate(values) if all(math.isnan(v) for v in r)]
    return {"parser": parser, "markers": markers, "frames": len(frames),
            "nan_rows": nan_rows, "last_time": times[-1]}


DATA_LINE = re.compile(r"[0-9][0-9. \t-]+")
ENDHEADER = re.compile(r"[ \t]*endheader[ \t]*")


def opensim_mot(text):
    lines = text.split("\n")
    n_rows = n_cols = 0
    in_degrees = None
    i = 0
    while True:
        if i >= len(lines):
            raise Broken("no endheader line")
        raw = lines[i].rstrip("\r")
        i += 1
        if ENDHEADER.fullmatch(raw):
            break
        if DATA_LINE.fullmatch(raw):
            raise Broken(f"header line {i} looks like data: missing end of header (DelimFileAdapter)")
        line = raw.strip(" \t")
        if not line:
            continue
        m = re.match(r"([^ \t=]*)[ \t=]*(.*)", line)
        key, rest = m.group(1), m.group(2)
        if key in ("nr", "nRows", "datarows"):
            n_rows = int(re.match(r"[+-]?\d*", rest).group(0) or 0)
        elif key in ("nc", "nColumns", "datacolumns"):
            n_cols = int(re.match(r"[+-]?\d*", rest).group(0) or 0)
        elif key == "inDegrees":
            in_degrees = rest
    if n_rows <= 0 or n_cols <= 0:
        raise Broken("Storage: nRows and nColumns must be given and positive")
    while i < len(lines) and lines[i].strip("\r") == "":
        i += 1
    labels = [t for t in tokenize(lines[i].rstrip("\r"), " \t") if t]
    i += 1
    if not labels or labels[0] != "time":
        raise Broken(f"the first column label must be time, not {labels[:1]}")
    if len(labels) != n_cols:
        raise Broken(f"{len(labels)} column labels but nColumns={n_cols}")
    rows = []
    while i < len(lines) and lines[i].strip("\r") != "":
        toks = [t for t in tokenize(lines[i].rstrip("\r"), " \t") if t]
        if len(toks) != n_cols:
            raise Broken(f"line {i + 1}: {len(toks)} values, expected nColumns={n_cols}")
        vals = [stod(t, f"line {i + 1}") for t in toks]
        if not all(math.isfinite(v) for v in vals):
            raise Broken(f"line {i + 1}: a non-finite value")
        rows.append(vals)
        i += 1
    if any(l.strip("\r") for l in lines[i:]):
        raise Broken(f"line {i + 1}: data after a blank line (DelimFileAdapter stops at it)")
    if len(rows) != n_rows:
        raise Broken(f"nRows={n_rows} but {len(rows)} rows (Storage reads exactly nRows)")
    for k in range(1, len(rows)):
        if not rows[k][0] > rows[k - 1][0]:
            raise Broken(f"time does not increase at row {k + 1}")
    return {"rows": len(rows), "labels": labels, "in_degrees": in_degrees,
            "times": [r[0] for r in rows], "first": rows[0]}


def main():
    kind, path = sys.argv[1], sys.argv[2]
    try:
        if kind == "trc":
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
            out = {"opensim": opensim_trc(text), "pose2sim": pose2sim_trc(path)}
        elif kind == "mot":
            with open(path, encoding="utf-8") as fh:
                out = {"opensim": opensim_mot(fh.read())}
        else:
            raise Broken(f"unknown kind {kind}")
    except Broken as e:
        print(f"{path}: {e}")
        sys.exit(1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
