"""Word tokenizer, vocabulary and GloVe word vectors for instructions (host side).

The tokenizer follows the R2R convention (Anderson et al., CVPR 2018, `Tokenizer.split_sentence`):
lowercase, split on non-word characters and keep punctuation as tokens, one token per punctuation
character. Unlike the R2R code it keeps apostrophes inside words (`"don't"`, `"room's"` stay one
token; R2R splits them into `don ' t`), and folds the typographic apostrophe `’` into `'`.

The vocabulary is built from training text with the R2R minimum count of 5 and a deterministic
order: special tokens first, then words by decreasing count, ties broken alphabetically. The ids
of the special tokens are fixed:

    <pad> = 0 (`PAD_ID`), <unk> = 1 (`UNK_ID`), <bos> = 2 (`BOS_ID`), <eos> = 3 (`EOS_ID`).

`load_word_vectors` reads the GloVe text format (Pennington et al., EMNLP 2014): one
`word v1 ... vD` line per word, separated by single spaces, optionally gzipped.
"""

from __future__ import annotations

import dataclasses
import gzip
import os
import re
import zlib
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from lrxr.data.episode import DataError

__all__ = [
    "BOS",
    "BOS_ID",
    "EOS",
    "EOS_ID",
    "PAD",
    "PAD_ID",
    "SPECIAL_TOKENS",
    "UNK",
    "UNK_ID",
    "VectorCoverage",
    "Vocab",
    "build_vocab",
    "load_word_vectors",
    "tokenize",
]

PAD = "<pad>"
UNK = "<unk>"
BOS = "<bos>"
EOS = "<eos>"
SPECIAL_TOKENS = (PAD, UNK, BOS, EOS)
PAD_ID = 0
"""Token id used to pad token sequences (the `<pad>` row of an embedding matrix is zero)."""
UNK_ID = 1
BOS_ID = 2
EOS_ID = 3

# A word is a run of word characters, possibly joined by single inner apostrophes ("don't");
# anything else that is not whitespace is punctuation, one token per character.
_TOKEN = re.compile(r"[^\W_]+(?:'[^\W_]+)*|[^\w\s]|_")
_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'"})


def tokenize(text: str) -> list[str]:
    """Splits an instruction into lowercase word and punctuation tokens.

    `"Walk past the table, then don't stop."` -> `['walk', 'past', 'the', 'table', ',', 'then',
    "don't", 'stop', '.']`. Punctuation is kept, one token per character (`"..."` gives three
    `"."` tokens); whitespace of any kind separates tokens and is never part of one.
    """
    if not isinstance(text, str):
        raise TypeError(f"tokenize expects a str, got {type(text).__name__}")
    return _TOKEN.findall(text.lower().translate(_APOSTROPHES))


@dataclasses.dataclass(frozen=True)
class Vocab:
    """An id <-> word table whose first four entries are the special tokens.

    Attributes:
        words: the word of each id; `words[:4] == SPECIAL_TOKENS`.
    """

    words: tuple[str, ...]
    _index: dict[str, int] = dataclasses.field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self):
        words = tuple(self.words)
        if words[: len(SPECIAL_TOKENS)] != SPECIAL_TOKENS:
            raise ValueError(
                f"a Vocab must start with the special tokens {SPECIAL_TOKENS}, got "
                f"{words[: len(SPECIAL_TOKENS)]}"
            )
        index: dict[str, int] = {}
        for i, word in enumerate(words):
            if not isinstance(word, str) or not word or word != word.strip() or "\n" in word:
                raise ValueError(
                    f"vocab entry {i} is not a non-empty word without surrounding "
                    f"whitespace: {word!r}"
                )
            if word in index:
                raise ValueError(f"vocab word {word!r} appears twice (ids {index[word]} and {i})")
            index[word] = i
        object.__setattr__(self, "words", words)
        object.__setattr__(self, "_index", index)

    def __len__(self) -> int:
        return len(self.words)

    def __contains__(self, word: object) -> bool:
        return word in self._index

    def id_of(self, word: str) -> int:
        """The id of a word, `UNK_ID` when it is not in the vocabulary."""
        return self._index.get(word, UNK_ID)

    def encode_tokens(self, tokens: Iterable[str]) -> list[int]:
        """Ids of already tokenized words (unknown words -> `UNK_ID`), unpadded."""
        get = self._index.get
        return [get(t, UNK_ID) for t in tokens]

    def encode_ids(self, text: str) -> list[int]:
        """Ids of `tokenize(text)`, unpadded and untruncated."""
        return self.encode_tokens(tokenize(text))

    def encode(
        self, text: str, max_length: int, *, add_bos: bool = False, add_eos: bool = False
    ) -> tuple[np.ndarray, int]:
        """Tokenizes, maps to ids and pads to a fixed length.

        Truncation keeps the first words: when `tokenize(text)` has more words than fit, the words
        past `max_length` (less one slot for each of `<bos>` / `<eos>` requested) are dropped; the
        requested markers are always kept, so `<eos>` is the last id even after truncation.

        Args:
            text: the instruction.
            max_length: `T`, the padded length.
            add_bos: start with `<bos>`.
            add_eos: end with `<eos>`.

        Returns:
            `(ids, length)`: ids `[T]` int32, `PAD_ID` after the first `length` entries.
        """
        room = max_length - int(add_bos) - int(add_eos)
        if room < 0:
            raise ValueError(f"max_length={max_length} leaves no room for the requested markers")
        ids = (
            ([BOS_ID] if add_bos else [])
            + self.encode_ids(text)[:room]
            + ([EOS_ID] if add_eos else [])
        )
        out = np.full((max_length,), PAD_ID, np.int32)
        out[: len(ids)] = ids
        return out, len(ids)

    def decode(
        self,
        ids: Sequence[int] | np.ndarray,
        length: int | None = None,
        *,
        strip_special: bool = True,
    ) -> str:
        """Joins the words of `ids[:length]` with single spaces.

        `<pad>` is always dropped; `<bos>` and `<eos>` are dropped unless `strip_special` is False;
        `<unk>` stays. For text without unknown words `decode(encode(text, T)[0])` equals
        `" ".join(tokenize(text))` whenever nothing was truncated.
        """
        ids = np.asarray(ids).reshape(-1)
        if length is not None:
            ids = ids[:length]
        drop = {PAD_ID, BOS_ID, EOS_ID} if strip_special else {PAD_ID}
        words = []
        for i in ids.tolist():
            if not 0 <= i < len(self.words):
                raise ValueError(f"token id {i} is outside the vocabulary of size {len(self)}")
            if i not in drop:
                words.append(self.words[i])
        return " ".join(words)

    def save(self, path: str | os.PathLike) -> None:
        """Writes the vocabulary as UTF-8 text, one word per line; line `i` (0-based) is id `i`."""
        Path(path).write_text("".join(w + "\n" for w in self.words), encoding="utf-8")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Vocab:
        """Reads a file written by `save`; `DataError` naming the file and line when malformed."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise _error(path, "vocabulary file not found", code="file_not_found") from None
        except UnicodeDecodeError as e:
            raise _error(path, f"vocabulary file is not UTF-8 ({e})") from None
        words = text.split("\n")
        if words and words[-1] == "":
            words.pop()
        seen: dict[str, int] = {}
        for i, word in enumerate(words):
            if not word or word != word.strip():
                raise _error(
                    path,
                    f"empty word or surrounding whitespace in {word!r}",
                    line=i + 1,
                    field="word",
                )
            if word in seen:
                raise _error(
                    path,
                    f"word {word!r} repeats line {seen[word] + 1}",
                    line=i + 1,
                    field="word",
                    code="duplicate_id",
                )
            seen[word] = i
        if tuple(words[: len(SPECIAL_TOKENS)]) != SPECIAL_TOKENS:
            raise _error(
                path,
                "the first lines must be the special tokens "
                f"{list(SPECIAL_TOKENS)}, got {words[: len(SPECIAL_TOKENS)]}",
            )
        return cls(tuple(words))


def build_vocab(texts: Iterable[str], *, min_count: int = 5, max_size: int | None = None) -> Vocab:
    """Builds a vocabulary from training instructions (R2R convention: words seen >= 5 times).

    Args:
        texts: instruction strings (tokenized with `tokenize`).
        min_count: keep words occurring at least this many times.
        max_size: cap on `len(vocab)`, the special tokens included; the most frequent words win.

    Returns:
        A `Vocab`: the special tokens, then words by decreasing count, ties alphabetical.
    """
    if min_count < 1:
        raise ValueError(f"min_count must be >= 1, got {min_count}")
    if max_size is not None and max_size < len(SPECIAL_TOKENS):
        raise ValueError(
            f"max_size must be >= {len(SPECIAL_TOKENS)} (the special tokens), got {max_size}"
        )
    counts: Counter[str] = Counter()
    for text in texts:
        counts.update(tokenize(text))
    for special in SPECIAL_TOKENS:
        counts.pop(special, None)
    words = sorted((w for w, c in counts.items() if c >= min_count), key=lambda w: (-counts[w], w))
    if max_size is not None:
        words = words[: max_size - len(SPECIAL_TOKENS)]
    return Vocab(SPECIAL_TOKENS + tuple(words))


@dataclasses.dataclass(frozen=True)
class VectorCoverage:
    """How much of a vocabulary a word-vector file covers (special tokens not counted).

    Attributes:
        found: vocabulary words that got a vector from the file.
        missing: the vocabulary words without one, in id order.
        total: vocabulary words considered (`len(vocab) - 4`).
        fraction: `found / total` (1.0 for a vocabulary of special tokens only).
        lowercase_matches: words matched only through a lowercased file word (cased files).
        lines: vector lines read.
    """

    found: int
    missing: tuple[str, ...]
    total: int
    fraction: float
    lowercase_matches: int
    lines: int


def _error(
    path: Path,
    reason: str,
    *,
    line: int | None = None,
    field: str | None = None,
    code: str = "bad_value",
) -> DataError:
    """A `DataError` for a text file: the record is the 1-based line."""
    return DataError(
        reason,
        file=str(path),
        record=None if line is None else f"line {line}",
        field=field,
        code=code,
    )


def _open_lines(path: Path) -> Iterator[tuple[int, bytes]]:
    """Yields `(line_number, raw_line)`; gzip is recognised by its magic bytes."""
    try:
        with open(path, "rb") as probe:
            magic = probe.read(2)
    except FileNotFoundError:
        raise _error(path, "word-vector file not found", code="file_not_found") from None
    opener = gzip.open if magic == b"\x1f\x8b" else open
    try:
        with opener(path, "rb") as f:
            yield from enumerate(f, start=1)
    except (OSError, EOFError, zlib.error) as e:
        raise _error(path, f"cannot read word-vector file ({e})", code="malformed_gzip") from None


def load_word_vectors(
    path: str | os.PathLike,
    vocab: Vocab,
    dim: int | None = None,
    *,
    missing: str = "normal",
    seed: int = 0,
    scale: float | None = None,
    check_all: bool = False,
) -> tuple[np.ndarray, VectorCoverage]:
    """Builds an embedding matrix for `vocab` from a GloVe text file (optionally gzipped).

    Each line is `word v1 ... vD`; the last `D` space-separated fields are the values, so the
    word may itself contain spaces (as in GloVe 840B). `D` is `dim`, or the field count of the
    first line less one. A word2vec-style header (`count dim` as the first line) is skipped.
    A vocabulary word takes the vector of its exact spelling, else of the first file word that
    lowercases to it. The `<pad>` row is always zero; the other special tokens take a vector
    from the file when it has one (e.g. `<unk>`), else they count as missing rows.

    Args:
        path: the vector file.
        vocab: the vocabulary giving the row order.
        dim: the vector size `D`; inferred from the first line when None.
        missing: rows without a vector: `"normal"` (i.i.d. normal, std `scale`) or `"zeros"`.
        seed: NumPy seed of the `"normal"` rows; the result does not depend on file order.
        scale: standard deviation of the `"normal"` rows; default the standard deviation of
            all values read (1.0 when none were).
        check_all: parse the values of every line. By default the field count of every line is
            checked, but the numbers only of lines whose word is used, which keeps reading a
            2M-word file fast.

    Returns:
        `(matrix, coverage)`: matrix `[len(vocab), D]` float32 and a `VectorCoverage`.

    Raises:
        DataError: naming the file, line and field of a malformed line (wrong field count,
            a value that is not a finite float, bytes that are not UTF-8), or a file without
            vectors.
    """
    if missing not in ("normal", "zeros"):
        raise ValueError(f"missing must be 'normal' or 'zeros', got {missing!r}")
    if dim is not None and dim < 1:
        raise ValueError(f"dim must be >= 1, got {dim}")
    path = Path(path)
    rows, exact, lines, dim = _read_vectors(path, vocab, dim, check_all=check_all)
    matrix = _embedding_matrix(rows, len(vocab), dim, missing=missing, seed=seed, scale=scale)
    return matrix, _coverage(vocab, rows, exact, lines)


def _read_vectors(
    path: Path, vocab: Vocab, dim: int | None, *, check_all: bool
) -> tuple[dict[int, np.ndarray], set[int], int, int]:
    """The vectors of `vocab`'s words in the file (see `load_word_vectors`).

    Returns:
        `(rows, exact, lines, dim)`: the vector of each vocabulary row found, the rows found
        by their exact spelling, the number of vector lines, and `D`.
    """
    rows: dict[int, np.ndarray] = {}
    exact: set[int] = set()
    lines = 0
    for number, fields in _fields(path):
        if lines == 0 and len(fields) == 2 and all(f.isdigit() for f in fields):
            dim = _header_dim(path, number, fields, dim)
            continue
        dim = _line_dim(path, number, fields, dim)
        lines += 1
        word = " ".join(fields[:-dim])
        if not word:
            raise _error(path, "empty word", line=number, field="word")
        row, is_exact = _vocab_row(vocab, word, rows, exact)
        if row is None and not check_all:
            continue
        vector = _parse_values(path, number, word, fields[-dim:])
        if row is None or row == PAD_ID:
            continue
        rows[row] = vector
        if is_exact:
            exact.add(row)
    if dim is None or lines == 0:
        raise _error(path, "no word vectors in the file")
    return rows, exact, lines, dim


def _fields(path: Path) -> Iterator[tuple[int, list[str]]]:
    """Yields `(line_number, space-separated fields)` of every line that is not blank."""
    for number, raw in _open_lines(path):
        try:
            line = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise _error(path, f"not UTF-8 ({e})", line=number) from None
        line = line.rstrip("\r\n").rstrip(" ")
        if line:
            yield number, line.split(" ")


def _header_dim(path: Path, number: int, fields: list[str], dim: int | None) -> int:
    """The `D` of a word2vec-style `count dim` header, checked against a given `dim`."""
    if dim is not None and int(fields[1]) != dim:
        raise _error(
            path, f"header gives dimension {fields[1]}, expected {dim}", line=number, field="dim"
        )
    return int(fields[1])


def _line_dim(path: Path, number: int, fields: list[str], dim: int | None) -> int:
    """`D` (from this line when none is known yet), checked against the line's field count."""
    if dim is None:
        dim = len(fields) - 1
        if dim < 1:
            raise _error(path, "a word without values", line=number, field="v1")
    if len(fields) < dim + 1:
        raise _error(
            path,
            f"expected a word and {dim} values, got {len(fields)} space-separated fields",
            line=number,
            field=f"v{len(fields)}",
        )
    return dim


def _vocab_row(
    vocab: Vocab, word: str, rows: dict[int, np.ndarray], exact: set[int]
) -> tuple[int | None, bool]:
    """The vocabulary row a file word fills, or None, and whether it matched exactly.

    An exact spelling wins over a lowercased match read earlier; a second lowercased match of
    a row, or any later line of a row already matched exactly, fills nothing.
    """
    row = vocab._index.get(word)
    is_exact = row is not None
    if row is None:
        row = vocab._index.get(word.lower())
        if row is not None and row in rows:
            row = None  # an earlier exact or lowercased match already holds this row
    if row is not None and row in exact:
        row = None  # duplicate word in the file: the first one wins
    return row, is_exact


def _parse_values(path: Path, number: int, word: str, values: list[str]) -> np.ndarray:
    """The `[D]` float32 vector of a line's values; every one must be a finite number."""
    try:
        vector = np.array(values, dtype=np.float32)
    except ValueError:
        bad = next(i for i, v in enumerate(values) if not _is_float(v))
        raise _error(
            path,
            f"value {values[bad]!r} of word {word!r} is not a number",
            line=number,
            field=f"v{bad + 1}",
        ) from None
    if not np.all(np.isfinite(vector)):
        bad = int(np.flatnonzero(~np.isfinite(vector))[0])
        raise _error(
            path,
            f"value {values[bad]!r} of word {word!r} is not finite",
            line=number,
            field=f"v{bad + 1}",
        )
    return vector


def _embedding_matrix(
    rows: dict[int, np.ndarray],
    size: int,
    dim: int,
    *,
    missing: str,
    seed: int,
    scale: float | None,
) -> np.ndarray:
    """The `[size, D]` float32 matrix: the vectors found, `missing` rows elsewhere, and a
    zero `<pad>` row."""
    found_rows = np.array(sorted(rows), np.int64)
    if missing == "zeros":
        matrix = np.zeros((size, dim), np.float32)
    else:
        if scale is None:
            scale = float(np.std(np.stack([rows[r] for r in found_rows]))) if rows else 1.0
        rng = np.random.default_rng(seed)
        matrix = rng.normal(0.0, scale, size=(size, dim)).astype(np.float32)
    if len(found_rows):
        matrix[found_rows] = np.stack([rows[r] for r in found_rows])
    matrix[PAD_ID] = 0.0
    return matrix


def _coverage(
    vocab: Vocab, rows: dict[int, np.ndarray], exact: set[int], lines: int
) -> VectorCoverage:
    """How many of the vocabulary's words (the special tokens aside) the file covered."""
    first_word = len(SPECIAL_TOKENS)
    missing_words = tuple(
        w for i, w in enumerate(vocab.words[first_word:], start=first_word) if i not in rows
    )
    total = len(vocab) - first_word
    found = total - len(missing_words)
    return VectorCoverage(
        found=found,
        missing=missing_words,
        total=total,
        fraction=found / total if total else 1.0,
        lowercase_matches=sum(1 for r in rows if r not in exact and r >= first_word),
        lines=lines,
    )


def _is_float(value: str) -> bool:
    try:
        float(value)
    except ValueError:
        return False
    return True
