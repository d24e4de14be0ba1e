r"""The baked tables file: write, read, verify. Runs on the robot: numpy and the stdlib only.

Like a calibration image flashed onto a controller, the file carries everything the loop needs
per tick (reference pose, desired body velocities, gains) and enough about its origin to refuse
a mismatch (the rate, the geometry, a hash of the configuration it was baked from). No
trajectory maths here: :mod:`omr_fw.bake` computes the rows, this module only stores them.

Layout (format version 1, every integer little-endian)::

    offset 0    8 bytes   magic b"\x89OMRTBL\n" (a high-bit byte and a newline, as PNG's magic:
                          7-bit or text-mode transfers damage it visibly)
    offset 8    u32       format version (1)
    offset 12   u32       header length H in bytes
    offset 16   H bytes   UTF-8 JSON object, padded with spaces so the data starts 16-aligned
    16 + H      n_rows × n_cols float32, little-endian, row-major (row k = tick k)
    end - 4     u32       CRC-32 (zlib.crc32) of every byte before it

The header names the columns and their units in storage order (``columns``), the row count,
the rate, the parameters the tables were baked from (``design``), their hash
(``config_hash``, see :func:`bake_hash`) and the summary figures of the bake. Time is not
stored: row k is at t = k / rate_hz.

Every file has the :data:`COLUMNS`; the improved design adds optional groups after them
(:data:`DELAYED_POSE_COLUMNS`, :data:`FEEDFORWARD_COLUMNS`). Columns are found by name, so
adding some needs no new format version: an older reader that does not know them ignores them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import struct
import zlib
from pathlib import Path
from typing import Any, TypeGuard, cast

import numpy as np
import numpy.typing as npt

from omr_fw import __version__
from omr_fw.config import Config, effective
from omr_fw.errors import TablesError
from omr_fw.files import TABLES_FILE_CAP_BYTES, read_regular_file

MAGIC = b"\x89OMRTBL\n"
#: Largest row or column count a header may state (the file's size is checked against it).
_MAX_DIMENSION = 1 << 31
#: Largest header read [bytes]; a baked header is about 3 kB.
MAX_HEADER_BYTES = 1 << 20
FORMAT_VERSION = 1
_PREAMBLE = struct.Struct("<8sII")
_CRC = struct.Struct("<I")
_DATA_ALIGN = 16
#: Smallest possible file: preamble, an empty header, no data, the CRC.
_MIN_SIZE = _PREAMBLE.size + _CRC.size

#: Environment variable that overrides the default tables location.
TABLES_ENV = "OMR_FW_TABLES"

#: The columns every tables file has, in storage order: (name, unit, meaning).
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("x_m", "m", "desired x, world frame"),
    ("y_m", "m", "desired y, world frame"),
    ("phi_rad", "rad", "desired heading φd, counter-clockwise from +x, unwrapped (continuous)"),
    ("vx_m_s", "m/s", "desired body-frame velocity Vxd (forward)"),
    ("vy_m_s", "m/s", "desired body-frame velocity Vyd (left)"),
    ("omega_rad_s", "rad/s", "desired yaw rate Ωd"),
    ("k1_1_s", "1/s", "gain K1 on the robot-frame x error (eq. 19)"),
    ("k2_1_s", "1/s", "gain K2 on the robot-frame y error (eq. 19)"),
    ("k3_1_s", "1/s", "gain K3 on the heading error (eq. 19)"),
    ("speed_m_s", "m/s", "desired path speed V = |(Vxd, Vyd)|"),
    ("curvature_1_m", "1/m", "signed path curvature κ (0 on a straight segment; ρ = 1/|κ|)"),
    ("w1_ff_rad_s", "rad/s", "wheel-side speed of wheel 1 for the desired body velocity"),
    ("w2_ff_rad_s", "rad/s", "wheel-side speed of wheel 2 for the desired body velocity"),
    ("w3_ff_rad_s", "rad/s", "wheel-side speed of wheel 3 for the desired body velocity"),
    ("w4_ff_rad_s", "rad/s", "wheel-side speed of wheel 4 for the desired body velocity"),
)
COLUMN_NAMES: tuple[str, ...] = tuple(c[0] for c in COLUMNS)

#: Optional columns (after the base ones, named in the header like them): the reference a
#: delayed pose estimate is compared with. Baked when ``controller.pose_delay_s`` is in force;
#: the controller uses them for its error when present.
DELAYED_POSE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("x_delayed_m", "m", "desired x at t − pose delay, what the delayed pose is compared with"),
    ("y_delayed_m", "m", "desired y at t − pose delay"),
    ("phi_delayed_rad", "rad", "desired heading at t − pose delay, unwrapped"),
)
#: Optional columns: the feedforward body velocity for lagging motors, q̇_d(t + lead) +
#: τ q̈_d(t + lead). Baked when lag or hold compensation is in force; the controller uses them
#: in place of the desired velocities in its feedforward when present.
FEEDFORWARD_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("vx_ff_m_s", "m/s", "feedforward Vx: Vxd ahead by the hold's lead, plus τ dVxd/dt"),
    ("vy_ff_m_s", "m/s", "feedforward Vy: Vyd ahead by the hold's lead, plus τ dVyd/dt"),
    ("omega_ff_rad_s", "rad/s", "feedforward Ω: Ωd ahead by the hold's lead, plus τ dΩd/dt"),
)

#: The configuration keys the tables depend on (a section name = all of its keys). The bus,
#: timeouts, pose and start sections and the encoder resolution only matter at run time and
#: do not change the hash. The wheel-speed limit is included: the bake checked the
#: feed-forward wheel speeds against it. The design's automatic keys enter as their resolved
#: values (:func:`bake_params`, ``effective``), so a key set to what the design would choose
#: anyway does not refuse the tables, and one that changes the bake does.
BAKE_KEYS: tuple[str, ...] = (
    "robot.wheel_radius_m", "robot.wheelbase_m", "robot.track_width_m",
    "wheels",
    "trajectory",
    "controller.rate_hz", "controller.design", "controller.zeta", "controller.g",
    "controller.gain_fallback",
    "limits.wheel_speed_limit_rad_s",
)
#: The geometry keys :func:`check_tables_match` names one by one.
_GEOMETRY_PREFIXES = ("robot.", "wheels.")


class Tables:
    """Baked tables in memory: the parsed header and a read-only float32 array.

    ``data[k, c]`` is row k (tick k, t = k / rate_hz) of column ``columns[c]``. The per-tick
    path reads :meth:`flat` (``mv[k * n_cols + c]``), which gives Python floats without
    allocating numpy scalars.
    """

    __slots__ = ("_flat", "_index", "columns", "data", "header", "n_rows", "rate_hz")

    def __init__(self, header: dict[str, Any], data: npt.ArrayLike,
                 where: str = "tables") -> None:
        """Check ``header`` against ``data`` (shape, columns, finiteness) and freeze both.

        The layout keys (``n_rows``, ``n_cols``, ``format_version``, ``dtype``,
        ``byte_order``) are set from ``data``; ``header`` must hold ``rate_hz`` and
        ``columns`` (a list of ``{"name", "unit", ...}`` objects in storage order).
        """
        arr = np.array(data, dtype=np.float32)
        if arr.ndim != 2:
            raise TablesError(f"data must be 2-D (rows, columns), got shape {arr.shape}", where)
        hdr = dict(header)
        hdr.update(format_version=FORMAT_VERSION, dtype="float32", byte_order="little",
                   n_rows=int(arr.shape[0]), n_cols=int(arr.shape[1]))
        rate, names = _check_header(hdr, where)
        _check_finite(arr, names, where)
        arr.setflags(write=False)
        self.header: dict[str, Any] = hdr
        self.data: npt.NDArray[np.float32] = arr
        self.columns: tuple[str, ...] = names
        self.rate_hz: float = rate
        self.n_rows: int = int(arr.shape[0])
        self._index = {n: i for i, n in enumerate(names)}
        self._flat: memoryview[float] = arr.data.cast("B").cast("f")

    @property
    def n_cols(self) -> int:
        """Number of columns."""
        return len(self.columns)

    @property
    def duration_s(self) -> float:
        """Time of the last row [s]: (n_rows - 1) / rate_hz."""
        return (self.n_rows - 1) / self.rate_hz

    def col(self, name: str) -> int:
        """Index of column ``name``; :class:`TablesError` if the tables lack it."""
        try:
            return self._index[name]
        except KeyError:
            raise TablesError(f"no column {name!r} (columns: {', '.join(self.columns)})",
                              "tables") from None

    def column(self, name: str) -> npt.NDArray[np.float32]:
        """Column ``name`` as a read-only float32 view."""
        return self.data[:, self.col(name)]

    def flat(self) -> memoryview[float]:
        """The data as a flat 1-D memoryview of format 'f', row-major: mv[k * n_cols + c]."""
        return self._flat


def tables_to_bytes(t: Tables) -> bytes:
    """The file image of ``t`` (deterministic: the same tables give the same bytes)."""
    text = json.dumps(t.header, sort_keys=True, ensure_ascii=False, allow_nan=False,
                      separators=(",", ":")).encode("utf-8")
    pad = -(_PREAMBLE.size + len(text)) % _DATA_ALIGN
    head = text + b" " * pad
    body = b"".join((_PREAMBLE.pack(MAGIC, FORMAT_VERSION, len(head)), head,
                     t.data.astype("<f4", copy=False).tobytes(order="C")))
    return body + _CRC.pack(zlib.crc32(body))


def tables_from_bytes(b: bytes | bytearray | memoryview, where: str) -> Tables:
    """Parse and verify a file image; every defect raises :class:`TablesError` at ``where``."""
    buf = bytes(b)
    size = len(buf)
    if size == 0:
        raise TablesError("empty file, expected an omr-fw tables file", where)
    if buf[:len(MAGIC)] != MAGIC[:min(size, len(MAGIC))]:
        raise TablesError(f"not an omr-fw tables file (starts with {buf[:8]!r}, expected "
                          f"{MAGIC!r})", where)
    if size < _MIN_SIZE:
        raise TablesError(f"truncated: {size} bytes, shorter than the {_MIN_SIZE}-byte "
                          f"minimum", where)
    _, version, head_len = _PREAMBLE.unpack_from(buf)
    if version != FORMAT_VERSION:
        raise TablesError(f"format version {version}, this omr-fw ({__version__}) reads "
                          f"version {FORMAT_VERSION}: bake the tables again with this version",
                          where)
    data_at = _PREAMBLE.size + head_len
    if head_len > MAX_HEADER_BYTES:
        raise TablesError(f"bad header: {head_len} bytes, more than the {MAX_HEADER_BYTES}-byte "
                          f"limit", where)
    if data_at + _CRC.size > size:
        raise TablesError(f"truncated: the {head_len}-byte header runs past the end of the "
                          f"file ({size} bytes)", where)
    (stored_crc,) = _CRC.unpack_from(buf, size - _CRC.size)
    crc = zlib.crc32(memoryview(buf)[:size - _CRC.size])
    corrupted = TablesError(f"corrupted: CRC-32 is {crc:#010x}, the file says "
                            f"{stored_crc:#010x}", where)
    try:
        header = _parse_header(buf[_PREAMBLE.size:data_at], where)
        n_rows, n_cols = header["n_rows"], header["n_cols"]
        _check_header(header, where)
    except TablesError:
        if crc != stored_crc:
            raise corrupted from None
        raise
    expected = data_at + 4 * n_rows * n_cols + _CRC.size
    if size != expected:
        raise TablesError(
            f"{'truncated' if size < expected else 'trailing bytes'}: the file has {size} bytes, "
            f"its header ({n_rows} rows × {n_cols} columns) needs {expected}", where)
    if crc != stored_crc:
        raise corrupted
    data = np.frombuffer(buf, dtype="<f4", count=n_rows * n_cols, offset=data_at)
    return Tables(header, data.reshape(n_rows, n_cols), where)


def write_tables(path: str | Path, tables: Tables) -> None:
    """Write ``tables`` to ``path`` atomically (a temporary file, then a rename).

    Missing parent directories are created (the default location usually does not exist yet).
    """
    target = Path(path)
    image = tables_to_bytes(tables)
    tmp: Path | None = None
    try:
        if target.is_dir():
            raise IsADirectoryError(21, "is a directory")
        for parent in target.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise NotADirectoryError(20, f"{parent} is not a directory")
                break
        target.parent.mkdir(parents=True, exist_ok=True)
        # A name of our own (not mkstemp's 0600 file): the tables get the umask's permissions.
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        with tmp.open("wb") as fh:
            fh.write(image)
        tmp.replace(target)
        tmp = None
    except OSError as exc:
        raise TablesError(f"cannot write the tables ({exc.strerror or exc})", str(path)) from None
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)


def read_tables(path: str | Path) -> Tables:
    """Read and verify a tables file (magic, version, sizes, CRC, header, finite data).

    Only a regular file of at most :data:`~omr_fw.files.TABLES_FILE_CAP_BYTES` is read.
    """
    where = str(path)
    try:
        image = read_regular_file(path, TABLES_FILE_CAP_BYTES, TablesError, "a tables file")
    except TablesError as exc:
        if exc.what == "file not found":
            raise TablesError("file not found (bake one with `omr-fw bake-tables`)",
                              where) from None
        raise
    return tables_from_bytes(image, where)


def default_tables_path() -> Path:
    """Where the bake writes and the firmware reads when no file is named.

    ``$OMR_FW_TABLES`` if set, else ``$XDG_DATA_HOME/omr-fw/tables.omrt`` with the XDG default
    ``~/.local/share`` when XDG_DATA_HOME is unset, empty or relative.
    """
    explicit = os.environ.get(TABLES_ENV, "")
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_DATA_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".local" / "share"
    return base / "omr-fw" / "tables.omrt"


def bake_params(cfg: Config) -> dict[str, Any]:
    """The bake-relevant configuration as JSON-ready nested dicts.

    :data:`BAKE_KEYS` as configured, and under ``effective`` the design in force
    (:func:`omr_fw.config.effective`) with what it makes bake-relevant.
    """
    out: dict[str, Any] = {}
    for key in BAKE_KEYS:
        node: Any = cfg
        for part in key.split("."):
            node = getattr(node, part)
        section, _, leaf = key.partition(".")
        value = dataclasses.asdict(cast(Any, node)) if dataclasses.is_dataclass(node) else node
        if leaf:
            out.setdefault(section, {})[leaf] = value
        else:
            out[section] = value
    eff = effective(cfg)
    out["effective"] = dataclasses.asdict(eff)
    if eff.time_scaling == "profile":
        # The profile respects the wheels' acceleration: only then does the bake depend on it.
        out["effective"]["wheel_accel_limit_rad_s2"] = cfg.limits.wheel_accel_limit_rad_s2
    result: dict[str, Any] = json.loads(json.dumps(out, allow_nan=False))  # tuples -> lists
    return result


def bake_hash(cfg: Config) -> str:
    """SHA-256 of the canonical JSON of :func:`bake_params`: equal iff the bake is the same."""
    text = json.dumps(bake_params(cfg), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True, allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode("ascii")).hexdigest()


def check_tables_match(tables: Tables, cfg: Config, where: str) -> None:
    """Refuse tables baked for another configuration, naming both values where it can.

    The rate and the geometry are named first (the usual mistakes), then any other
    bake-relevant key that differs, then the hash as the final word.
    """
    rate = cfg.controller.rate_hz
    if tables.rate_hz != rate:
        raise TablesError(f"tables baked at {tables.rate_hz:g} Hz, config runs at {rate:g} Hz; "
                          f"bake them again with `omr-fw bake-tables --rate {rate:g}`", where)
    baked = tables.header.get("design")
    if isinstance(baked, dict) and "effective" not in baked:
        raise TablesError(f"tables baked by omr-fw {tables.header.get('tool_version', '?')} "
                          f"before controller.design existed (their header has no resolved "
                          f"design): bake them again with `omr-fw bake-tables`", where)
    if isinstance(baked, dict):
        diffs = _differences(_leaves(baked), _leaves(bake_params(cfg)))
        diffs.sort(key=lambda d: not d[0].startswith(_GEOMETRY_PREFIXES))
        if diffs:
            shown = "; ".join(f"{k} = {_fmt(a)} in the tables, {_fmt(b)} in the config"
                              for k, a, b in diffs[:3])
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            kind = "geometry" if diffs[0][0].startswith(_GEOMETRY_PREFIXES) else "configuration"
            raise TablesError(f"tables baked for another {kind}: {shown}{more}", where)
    want = bake_hash(cfg)
    got = tables.header.get("config_hash")
    if got != want:
        raise TablesError(f"tables baked for another configuration (config_hash {_plain(got)} in "
                          f"the tables, {want} for this config)", where)


def check_tables_dbc(tables: Tables, dbc_sha256: str | None, where: str) -> None:
    """Refuse tables baked against another DBC (``dbc_sha256`` in the header, hex).

    The bake checks the configuration against the DBC (ranges, cycle times), so tables from
    another protocol are not known to fit this one. Tables whose header has no ``dbc_sha256``
    (baked by an omr-fw that did not record it) are accepted: the start-up report says so.
    """
    baked = tables.header.get("dbc_sha256")
    if baked is None or dbc_sha256 is None or baked == dbc_sha256:
        return
    raise TablesError(f"tables baked against DBC sha256 {baked}, the DBC in use is "
                      f"{dbc_sha256}: bake them again with `omr-fw bake-tables`", where)


def summarize(t: Tables) -> dict[str, Any]:
    """The figures ``tables info`` and the bake report print, JSON-ready (None = infinite).

    Gain, speed and yaw-rate ranges come from the stored float32 columns; the curvature
    radius range, the g bound and the fallback count from the header (the bake computed them
    on the continuous curve).
    """
    h = t.header
    out: dict[str, Any] = {
        "n_rows": t.n_rows, "n_cols": t.n_cols, "rate_hz": t.rate_hz,
        "duration_s": t.duration_s,
    }
    for key in ("min_duration_s", "path_length_m", "v_max_m_s", "speed_min_m_s",
                "speed_max_m_s", "zeta", "g", "g_bound", "gain_fallback", "fallback_rows",
                "rho_min_m", "rho_max_m", "max_wheel_speed_rad_s", "max_motor_speed_rad_s",
                "wheel_speed_limit_rad_s",
                "heading_mode", "time_scaling", "controller_design", "omega_n_floor_1_s",
                "lag_compensation_s", "pose_delay_s", "hold_compensation",
                "config_hash", "dbc_sha256", "tool_version", "created"):
        out[key] = h.get(key)
    for name, key in (("k1_1_s", "k1"), ("k2_1_s", "k2"), ("k3_1_s", "k3")):
        col = t.column(name)
        out[f"{key}_min_1_s"] = _f32(float(col.min()))
        out[f"{key}_max_1_s"] = _f32(float(col.max()))
    out["omega_abs_max_rad_s"] = _f32(float(np.abs(t.column("omega_rad_s")).max()))
    out["format_version"] = h.get("format_version")
    return out


def describe(s: dict[str, Any]) -> str:
    """One paragraph of :func:`summarize`'s figures, for people."""
    rho_max = "∞" if s.get("rho_max_m") is None else f"{s['rho_max_m']:.3f}"
    rho_min = "∞" if s.get("rho_min_m") is None else f"{s['rho_min_m']:.3f}"
    bound = "none (ζ >= 1)" if s.get("g_bound") is None else f"{s['g_bound']:.4g}"
    parts = [
        f"{s['n_rows']} rows at {s['rate_hz']:g} Hz = {s['duration_s']:.6g} s",
        (f"path {_num(s.get('path_length_m'), '.5g')} m, speed "
         f"{_num(s.get('speed_min_m_s'))}…{_num(s.get('speed_max_m_s'))} m/s "
         f"(limit {_num(s.get('v_max_m_s'), 'g')})"),
        f"ρ {rho_min}…{rho_max} m, max |Ωd| {s['omega_abs_max_rad_s']:.4g} rad/s",
        (f"ζ = {_num(s.get('zeta'), 'g')}, g = {_num(s.get('g'), 'g')} 1/m² (eq. 20 bound "
         f"{bound}), fallback {s.get('gain_fallback')} on {s.get('fallback_rows')} rows"),
        (f"K1 {s['k1_min_1_s']:.3g}…{s['k1_max_1_s']:.3g}, K2 {s['k2_min_1_s']:.3g}…"
         f"{s['k2_max_1_s']:.3g}, K3 {s['k3_min_1_s']:.3g}…{s['k3_max_1_s']:.3g} 1/s"),
        (f"max wheel speed {_num(s.get('max_wheel_speed_rad_s'), '.4g')} rad/s (limit "
         f"{_num(s.get('wheel_speed_limit_rad_s'), 'g')})"),
    ]
    if s.get("controller_design") not in (None, "paper") or s.get("time_scaling") == "profile":
        parts.append(
            f"{s.get('controller_design')} design: {s.get('time_scaling')} timing, "
            f"{s.get('heading_mode')} heading, ωn floor "
            f"{_num(s.get('omega_n_floor_1_s'), 'g')} 1/s, lag compensation "
            f"{_num(s.get('lag_compensation_s'), 'g')} s, pose delay "
            f"{_num(s.get('pose_delay_s'), 'g')} s, hold compensation "
            f"{'on' if s.get('hold_compensation') else 'off'}")
    return "; ".join(parts) + "."


def _num(v: Any, fmt: str = ".4f") -> str:
    return "?" if not isinstance(v, (int, float)) else format(v, fmt)


def _f32(v: float) -> float:
    """A float32 value as its shortest decimal, so JSON shows 0.0328, not 0.03281155601143837."""
    return float(str(np.float32(v)))


def _plain(v: Any) -> str:
    """A header string in a message as it is when printable ASCII, else as JSON (one line)."""
    return v if isinstance(v, str) and v.isascii() and v.isprintable() else json.dumps(v)


def _fmt(v: Any) -> str:
    """A header value in a message: JSON, ASCII only, so no value can break the one line."""
    return json.dumps(v)


def _leaves(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_leaves(v, key + "."))
        else:
            out[key] = v
    return out


def _differences(a: dict[str, Any], b: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def _parse_header(raw: bytes, where: str) -> dict[str, Any]:
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TablesError(f"corrupted header (not UTF-8 JSON: {exc})", where) from None
    except RecursionError:
        raise TablesError("corrupted header (JSON nested too deeply)", where) from None
    except ValueError:      # an integer of more than 4300 digits
        raise TablesError("corrupted header (a number too long to read)", where) from None
    if not isinstance(header, dict):
        raise TablesError("corrupted header (not a JSON object)", where)
    for key in ("n_rows", "n_cols"):
        v = header.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= _MAX_DIMENSION:
            raise TablesError(f"bad header: {key} must be a positive integer (at most "
                              f"{_MAX_DIMENSION}), got {_brief(v)}", where)
    return header


def _check_header(h: dict[str, Any], where: str) -> tuple[float, tuple[str, ...]]:
    """Validate the layout keys; returns the rate and the column names."""
    rate = h.get("rate_hz")
    if not _is_number(rate) or not rate > 0:
        raise TablesError(f"bad header: rate_hz must be a positive number, got {_brief(rate)}",
                          where)
    _check_header_fields(h, where)
    if h.get("dtype") != "float32" or h.get("byte_order") != "little":
        raise TablesError(f"bad header: data must be little-endian float32, got "
                          f"{h.get('byte_order')!r} {h.get('dtype')!r}", where)
    cols = h.get("columns")
    if not isinstance(cols, list) or not all(
            isinstance(c, dict) and isinstance(c.get("name"), str)
            and isinstance(c.get("unit"), str) for c in cols):
        raise TablesError("bad header: columns must be a list of {name, unit} objects", where)
    names = tuple(c["name"] for c in cols)
    if len(names) != h.get("n_cols"):
        raise TablesError(f"bad header: {len(names)} column names for {h.get('n_cols')} "
                          f"columns", where)
    if len(set(names)) != len(names):
        raise TablesError("bad header: duplicate column names", where)
    missing = [n for n in COLUMN_NAMES if n not in names]
    if missing:
        raise TablesError(f"lacks the column(s) {', '.join(missing)} the firmware needs", where)
    return float(rate), names


#: Header fields of the bake's summary by the JSON type they must have when present (the
#: commands print and compare them: a string where a number belongs must be refused, not
#: crash the report).
_NUMBER_FIELDS = ("duration_s", "min_duration_s", "path_length_m", "v_max_m_s", "speed_min_m_s",
                  "speed_max_m_s", "zeta", "g", "max_wheel_speed_rad_s", "max_motor_speed_rad_s",
                  "wheel_speed_limit_rad_s", "omega_n_floor_1_s", "lag_compensation_s",
                  "pose_delay_s")
_NULLABLE_NUMBER_FIELDS = ("g_bound", "rho_min_m", "rho_max_m")
_STRING_FIELDS = ("format", "config_hash", "controller_design", "created", "gain_fallback",
                  "heading_mode", "time_scaling", "tool_version")
_NULLABLE_STRING_FIELDS = ("zero_curvature",)


def _check_header_fields(h: dict[str, Any], where: str) -> None:
    """Each summary field present has its type: a finite number, an integer, a string."""
    for key in (*_NUMBER_FIELDS, *_NULLABLE_NUMBER_FIELDS):
        if key in h and not (_is_number(h[key]) or (h[key] is None
                                                      and key in _NULLABLE_NUMBER_FIELDS)):
            raise TablesError(f"bad header: {key} must be a finite number, got "
                              f"{_brief(h[key])}", where)
    for key in (*_STRING_FIELDS, *_NULLABLE_STRING_FIELDS):
        if key in h and not (isinstance(h[key], str) or (h[key] is None
                                                         and key in _NULLABLE_STRING_FIELDS)):
            raise TablesError(f"bad header: {key} must be a string, got {_brief(h[key])}", where)
    rows = h.get("fallback_rows", 0)
    if isinstance(rows, bool) or not isinstance(rows, int) or rows < 0:
        raise TablesError(f"bad header: fallback_rows must be a count, got {_brief(rows)}",
                          where)
    if not isinstance(h.get("hold_compensation", False), bool):
        raise TablesError(f"bad header: hold_compensation must be true or false, got "
                          f"{_brief(h['hold_compensation'])}", where)
    if not isinstance(h.get("design", {}), dict):
        raise TablesError(f"bad header: design must be an object, got {_brief(h['design'])}",
                          where)


def _is_number(v: Any) -> TypeGuard[float]:
    """A JSON number that is a finite float (an integer of 400 digits is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _brief(v: Any) -> str:
    """A header value for a message, cut short (a corrupted header can hold anything)."""
    text = repr(v) if not isinstance(v, int) or abs(v) < 10**15 else \
        f"an integer of {len(str(abs(v)))} digits"
    return text if len(text) <= 60 else text[:57] + "..."


def _check_finite(arr: npt.NDArray[np.float32], names: tuple[str, ...], where: str) -> None:
    bad = ~np.isfinite(arr)
    if np.any(bad):
        k, c = (int(i) for i in np.argwhere(bad)[0])
        raise TablesError(f"non-finite value {arr[k, c]} in column {names[c]}, row {k}", where)
