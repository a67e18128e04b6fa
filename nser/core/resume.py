"""What a resumed folder must match: a key over everything that changes a job's output.

A resumable job (generate, label, evaluate) reuses finished parts of its folder only when they
were made with the same configuration. The configuration that matters is gathered by the job
(its "material": the composed config groups it uses), files named in it are replaced by their
content hash (a goal file, a checkpoint: the same path with other content is another source),
and the key is a hash of the whole. A folder holding another key is refused with the keys that
differ, so results are never mixed or silently reused.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nser.core.errors import ConfigError
from nser.core.io import read_json, write_json

RESUME_FILE = "resume.json"
# keys that bound how long a job may run, not what it makes: left out of every key
UNKEYED = {"flight": ("wall_timeout_s",)}
_HASHES: dict[tuple[str, int, int], str] = {}


def file_sha1(path: str | os.PathLike) -> str:
    """SHA-1 of a file's content (cached per path, size and modification time)."""
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        h = hashlib.sha1()
        with p.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        _HASHES[key] = h.hexdigest()
    return _HASHES[key]


def identify_files(obj: Any) -> Any:
    """``obj`` with every string that names an existing file replaced by ``path@sha1:<hash>``."""
    if isinstance(obj, Mapping):
        return {k: identify_files(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [identify_files(v) for v in obj]
    if isinstance(obj, str) and obj and len(obj) < 4096:
        try:
            if Path(obj).is_file():
                return f"{obj}@sha1:{file_sha1(obj)}"
        except OSError:
            pass
    return obj


def without_unkeyed(cfg: Mapping) -> dict:
    """``cfg`` (a job config or a part of one) without the :data:`UNKEYED` keys."""
    out = dict(cfg)
    for group, keys in UNKEYED.items():
        if isinstance(out.get(group), Mapping):
            out[group] = {k: v for k, v in out[group].items() if k not in keys}
    return out


def config_key(material: Any) -> str:
    """A short stable hash of JSON-like ``material``."""
    text = json.dumps(material, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _short(v: Any) -> str:
    """A value for a message: long strings (paths) keep their end, lists their first items."""
    if isinstance(v, list | tuple) and v and all(isinstance(x, str) for x in v):
        more = f", ... ({len(v)} items)" if len(v) > 3 else ""
        return "[" + ", ".join(_short(x) for x in v[:3]) + more + "]"
    text = json.dumps(v, default=str) if not isinstance(v, str) else v
    if "@sha1:" in text and len(text) > 60:  # a file by content: the end of its path, short hash
        path, digest = text.rsplit("@sha1:", 1)
        return f"...{path[-40:]}@sha1:{digest[:8]}"
    if isinstance(v, str) and len(text) > 60:
        return "..." + text[-57:]
    return text if len(text) <= 60 else text[:57] + "..."


def config_diff(old: Any, new: Any, prefix: str = "") -> list[str]:
    """``key: old → new`` for every dotted key whose value differs."""
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        out = []
        for k in sorted(set(old) | set(new), key=str):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in old:
                out.append(f"{key}: (absent) → {_short(new[k])}")
            elif k not in new:
                out.append(f"{key}: {_short(old[k])} → (absent)")
            else:
                out.extend(config_diff(old[k], new[k], key))
        return out
    if json.dumps(old, sort_keys=True, default=str) != json.dumps(new, sort_keys=True, default=str):
        return [f"{prefix or '(value)'}: {_short(old)} → {_short(new)}"]
    return []


def describe_changes(old: Any, new: Any, limit: int = 6) -> str:
    """The first ``limit`` differences, values changed before keys added or removed (a new
    option of the project's own shows as added to every older record)."""
    changes = sorted(config_diff(old, new), key=lambda c: "(absent)" in c)
    more = f"; and {len(changes) - limit} more" if len(changes) > limit else ""
    return "; ".join(changes[:limit]) + more if changes else "the recorded key differs"


def check_folder(out: Path, job: str, material: Mapping, has_results: bool, hint: str) -> str:
    """Refuse ``out`` when it holds results of another configuration; else record ``material``.

    ``has_results``: the folder already holds finished parts (a folder with parts and no record
    was made before records were kept: its configuration is unknown, so it is refused too; a
    record without results, of a job that stopped early, is replaced).
    Returns the key."""
    key = config_key(material)
    f = Path(out) / RESUME_FILE
    if f.is_file():
        doc = read_json(f)
        if doc.get("key") == key:
            return key
        if not has_results:  # a record of a job that stopped before any result: nothing to mix
            write_json(f, {"job": job, "key": key, "config": material})
            return key
        raise ConfigError(
            f"{out} holds {job} results made with another configuration "
            f"({describe_changes(doc.get('config', {}), material)}); they are never mixed with "
            f"new ones or reused. {hint}"
        )
    if has_results:
        raise ConfigError(
            f"{out} holds {job} results but no record of the configuration that made them "
            f"({RESUME_FILE}), so they cannot be resumed safely. {hint}"
        )
    write_json(f, {"job": job, "key": key, "config": material})
    return key
