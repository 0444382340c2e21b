"""Answer keys for predict-then-run exercises, kept out of plain sight.

An exercise's metadata stores the intended choice only as a salted SHA-256 digest, and the
explanation of the intended outcome sealed with a key derived from that choice. This keeps a
learner from *seeing* the answer while reading the exercise file, the page or the CLI output
before they commit. It is not secrecy: the salt is public, so anyone can hash each of the three
letters (or evaluate the exercise's predicates, or read the chapter) and find the answer.

Authoring: `python -m graders.predict.keys ex1 B explanation.txt` prints the metadata entries.
"""

from __future__ import annotations

import base64
import hashlib
import secrets
import sys

_MAGIC = b"z2r-explanation:"  # a wrong key decodes to noise; this prefix tells the two apart


def answer_digest(exercise_id: str, salt: str, choice: str) -> str:
    """The salted digest stored in place of the intended choice."""
    return hashlib.sha256(f"z2r-answer\0{exercise_id}\0{salt}\0{choice}".encode()).hexdigest()


def is_intended(meta: dict, choice: str | None) -> bool:
    """Whether `choice` is the exercise's intended outcome (False for None)."""
    if choice is None:
        return False
    return secrets.compare_digest(
        answer_digest(meta["id"], meta["answer_salt"], choice), meta["answer_sha256"])


def _keystream(exercise_id: str, salt: str, choice: str, length: int) -> bytes:
    seed = hashlib.sha256(f"z2r-seal\0{exercise_id}\0{salt}\0{choice}".encode()).digest()
    blocks = (hashlib.sha256(seed + i.to_bytes(4, "big")).digest()
              for i in range(length // 32 + 1))
    return b"".join(blocks)[:length]


def seal(text: str, exercise_id: str, salt: str, choice: str) -> str:
    """Encode `text` so that only the (exercise, salt, choice) triple decodes it."""
    plain = _MAGIC + text.encode()
    stream = _keystream(exercise_id, salt, choice, len(plain))
    return base64.b64encode(bytes(a ^ b for a, b in zip(plain, stream, strict=True))).decode()


def unseal(blob: str, exercise_id: str, salt: str, choice: str) -> str | None:
    """The sealed text, or None when `choice` is not the letter it was sealed with."""
    try:
        data = base64.b64decode(blob.encode(), validate=True)
    except ValueError:
        return None
    stream = _keystream(exercise_id, salt, choice, len(data))
    plain = bytes(a ^ b for a, b in zip(data, stream, strict=True))
    if not plain.startswith(_MAGIC):
        return None
    try:
        return plain[len(_MAGIC):].decode()
    except UnicodeDecodeError:
        return None


def author_entries(exercise_id: str, choice: str, explanation: str, salt: str | None = None,
                   width: int = 76) -> str:
    """The `EXERCISE` dict entries (Python source) for a new or changed answer key."""
    salt = salt or secrets.token_hex(8)
    blob = seal(explanation, exercise_id, salt, choice)
    pieces = [blob[i:i + width] for i in range(0, len(blob), width)]
    lines = [f'    "answer_salt": "{salt}",',
             f'    "answer_sha256": "{answer_digest(exercise_id, salt, choice)}",',
             '    "explanation_sealed": (']
    lines += [f'        "{p}"' for p in pieces]
    lines.append("    ),")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print("usage: python -m graders.predict.keys EXERCISE_ID CHOICE EXPLANATION_FILE",
              file=sys.stderr)
        return 2
    exercise_id, choice, path = argv
    with open(path, encoding="utf-8") as f:
        print(author_entries(exercise_id, choice.upper(), f.read().strip()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
