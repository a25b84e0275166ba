"""A small reader of TacView ACMI 2.x text files, written from the format's public description
(Tacview, "Technical Reference - ACMI flight recordings 2.1/2.2", tacview.net/documentation/acmi),
independently of alignenv's writer, for the tests.

What it implements of the description:

* the header: the first two lines must be ``FileType=text/acmi/tacview`` and
  ``FileVersion=2.x``;
* ``//`` comment lines and empty lines are ignored; a line ending in a backslash continues
  on the next line (multi-line values); ``\\,`` is a comma inside a value;
* ``#<seconds>``: a new time frame, in seconds after ``0,ReferenceTime``;
* ``<id>,<Name>=<value>,...``: object *id* (hexadecimal; 0 is the global object) gets
  the properties; properties persist until changed;
* ``-<id>``: the object leaves the battlefield;
* ``T=`` (transform): ``Lon|Lat|Alt``, ``Lon|Lat|Alt|U|V``, ``Lon|Lat|Alt|Roll|Pitch|Yaw``
  or ``Lon|Lat|Alt|Roll|Pitch|Yaw|U|V|Heading``; longitude and latitude [deg] are offsets
  from ``ReferenceLongitude``/``ReferenceLatitude``, altitude [m], angles [deg]; an empty
  component keeps its previous value.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from typing import Any

TRANSFORM_LAYOUTS = {
    3: ("lon", "lat", "alt"),
    5: ("lon", "lat", "alt", "u", "v"),
    6: ("lon", "lat", "alt", "roll", "pitch", "yaw"),
    9: ("lon", "lat", "alt", "roll", "pitch", "yaw", "u", "v", "heading"),
}


class AcmiFormatError(ValueError):
    pass


@dataclass
class Acmi:
    file_type: str
    file_version: str
    globals: dict[str, str] = field(default_factory=dict)
    #: (time [s], {object id: {property: value}}) per frame, in file order; the
    #: properties are those set in that frame (T already decoded into a dict).
    frames: list[tuple[float, dict[int, dict[str, Any]]]] = field(default_factory=list)
    #: id -> the object's current (persistent) properties after the whole file.
    objects: dict[int, dict[str, Any]] = field(default_factory=dict)
    removed: list[tuple[float, int]] = field(default_factory=list)

    @property
    def reference_time(self) -> _dt.datetime:
        s = self.globals["ReferenceTime"]
        if not s.endswith("Z"):
            raise AcmiFormatError(f"ReferenceTime {s!r} is not UTC (must end in Z)")
        return _dt.datetime.fromisoformat(s[:-1]).replace(tzinfo=_dt.timezone.utc)

    def track(self, obj: int) -> list[tuple[float, dict[str, float]]]:
        """(time, full transform after that frame) for every frame that sets T of *obj*."""
        out, state = [], {}
        for t, objs in self.frames:
            if obj in objs and "T" in objs[obj]:
                state = {**state, **objs[obj]["T"]}
                out.append((t, dict(state)))
        return out


def _split(line: str) -> list[str]:
    parts, cur, i = [], [], 0
    while i < len(line):
        c = line[i]
        if c == "\\" and i + 1 < len(line):
            cur.append(line[i + 1])
            i += 2
            continue
        if c == ",":
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(c)
        i += 1
    parts.append("".join(cur))
    return parts


def _transform(raw: str, ref_lon: float, ref_lat: float) -> dict[str, float]:
    comps = raw.split("|")
    names = TRANSFORM_LAYOUTS.get(len(comps))
    if names is None:
        raise AcmiFormatError(f"T={raw!r}: {len(comps)} components, expected 3, 5, 6 or 9")
    out: dict[str, float] = {}
    for n, c in zip(names, comps, strict=True):
        if c.strip() == "":
            continue
        v = float(c)
        out[n] = v + (ref_lon if n == "lon" else ref_lat if n == "lat" else 0.0)
    return out


def parse_acmi(text: str) -> Acmi:
    lines = text.splitlines()
    # Logical lines: join backslash-continued physical lines.
    logical: list[str] = []
    buf = ""
    for ln in lines:
        if ln.endswith("\\") and not ln.endswith("\\\\"):
            buf += ln[:-1] + "\n"
            continue
        logical.append(buf + ln)
        buf = ""
    if buf:
        logical.append(buf)
    if len(logical) < 2:
        raise AcmiFormatError("missing header")
    head = [ln.lstrip("\ufeff").strip() for ln in logical[:2]]
    if head[0] != "FileType=text/acmi/tacview":
        raise AcmiFormatError(f"first line {head[0]!r} is not FileType=text/acmi/tacview")
    if not head[1].startswith("FileVersion=2."):
        raise AcmiFormatError(f"second line {head[1]!r} is not FileVersion=2.x")
    acmi = Acmi(file_type=head[0].split("=", 1)[1], file_version=head[1].split("=", 1)[1])
    t = 0.0
    frame: dict[int, dict[str, Any]] = {}
    started = False
    for ln in logical[2:]:
        s = ln.strip()
        if not s or s.startswith("//"):
            continue
        if s.startswith("#"):
            if started:
                acmi.frames.append((t, frame))
            t, frame, started = float(s[1:]), {}, True
            continue
        if s.startswith("-"):
            acmi.removed.append((t, int(s[1:], 16)))
            continue
        parts = _split(s)
        oid = int(parts[0], 16)
        props: dict[str, Any] = {}
        for p in parts[1:]:
            if "=" not in p:
                raise AcmiFormatError(f"property {p!r} of object {parts[0]} has no '='")
            k, v = p.split("=", 1)
            props[k] = v
        if oid == 0:
            acmi.globals.update(props)
            continue
        if "T" in props:
            props["T"] = _transform(props["T"], float(acmi.globals.get("ReferenceLongitude", 0)),
                                    float(acmi.globals.get("ReferenceLatitude", 0)))
        frame.setdefault(oid, {}).update(props)
        cur = acmi.objects.setdefault(oid, {})
        for k, v in props.items():
            cur[k] = {**cur.get("T", {}), **v} if k == "T" else v
    if started:
        acmi.frames.append((t, frame))
    return acmi
