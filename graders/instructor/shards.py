"""Which share of a class one machine grades: `grade-dir DIR --shard K/N`.

A folder belongs to shard 1 + (the first 8 bytes of the sha256 of its results key, as an
integer) mod N: decided by the name alone, the same on every machine and Python, so the N
shards never overlap and together hold the whole class, whatever order the machines run in
or the folders were listed in. A shard's results JSON carries, under the class entry, the
shard (K, N, its keys, the whole class's keys in class order), what its grading depended on
(the journal's course: the harness code, the exercises, the course key's fingerprint, the
settings) and every result in full, so that `python -m graders merge` (merge.py) rebuilds from
the shards alone exactly what one run over the whole class writes.
"""

from __future__ import annotations

import hashlib
import re
from typing import Any

MAX_SHARDS = 10_000


class ShardError(ValueError):
    """A --shard that is not K/N with 1 <= K <= N (grade-dir exits 2 with this message)."""


def parse_shard(text: str) -> tuple[int, int]:
    """`K/N` as (K, N), or the ShardError saying what a shard must be."""
    found = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text or "")
    wanted = ("--shard takes K/N: this machine's shard K of N shards, 1 <= K <= N "
              "(e.g. --shard 2/3)")
    if not found:
        raise ShardError(f"{wanted}, not {text!r}")
    index, count = int(found.group(1)), int(found.group(2))
    if not 1 <= count <= MAX_SHARDS:
        raise ShardError(f"{wanted}; N must be between 1 and {MAX_SHARDS}, not {count}")
    if not 1 <= index <= count:
        raise ShardError(f"{wanted}; K must be between 1 and {count}, not {index}")
    return index, count


def shard_of(key: str, count: int) -> int:
    """The shard (1..count) that grades the folder whose results key is `key`."""
    digest = hashlib.sha256(key.encode("utf-8", "surrogatepass")).digest()
    return 1 + int.from_bytes(digest[:8], "big") % count


def shard_entry(index: int, count: int, class_keys: list[str], course: dict[str, Any],
                records: dict[str, list[dict]]) -> dict[str, Any]:
    """What a shard's results JSON says about itself (its class entry's "shard"): `records`
    are its graded submissions' results, as its journal holds them; `complete`, whether that
    is every folder of its share."""
    share = [k for k in class_keys if shard_of(k, count) == index]
    return {"index": index, "count": count, "graded": share, "class": list(class_keys),
            "complete": all(k in records for k in share), "course": course,
            "records": records}


def folder_name(key: str) -> str:
    """The folder name whose results key is `key` (graders.results.result_key undone: \\\\ is
    a backslash, \\udcNN the undecodable byte NN)."""
    if "\\" not in key:
        return key
    out, i = [], 0
    while i < len(key):
        if key.startswith("\\\\", i):
            out.append("\\")
            i += 2
        elif key.startswith("\\u", i) and re.fullmatch(r"[0-9a-f]{4}", key[i + 2:i + 6]):
            out.append(chr(int(key[i + 2:i + 6], 16)))
            i += 6
        else:
            out.append(key[i])
            i += 1
    return "".join(out)
