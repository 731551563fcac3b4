"""The thesis text format: every shared file parses, round trips, and each malformed case is named."""

from pathlib import Path

import numpy as np
import pytest

from record.thesis_format import ThesisFormatError, read_thesis_file, write_thesis_file

from .paths import thesis_demos


def _write(path: Path, rows: list[list[str]], extra: str = "") -> Path:
    path.write_text("\n".join(sum((["-"] + r for r in rows), [])) + extra)
    return path


def _row(flag: str = "0", n: int = 21) -> list[str]:
    return (["500"] * 13 + ["0.1", "-0.2", "0.3", "0", "0.7071068", "0", "-0.7071068", flag])[:n]


HAPTIC_SETS = ("hammerShelf", "bottlePlace", "canDrop", "knifePlace", "mugPlace", "cubeFit")


def _sets() -> list[Path]:
    """Every folder holding demo files, however deep (``iCub/hammer``): new sets may be added."""
    return sorted({f.parent for f in thesis_demos().rglob("reach*.txt")})


def test_shared_sets_pair_reach_and_manip_files():
    sets = _sets()
    names = {s.relative_to(thesis_demos()).as_posix() for s in sets}
    assert set(HAPTIC_SETS) <= names, names
    for s in sets:
        reach = {f.name[5:] for f in s.glob("reach*.txt")}
        manip = {f.name[5:] for f in s.glob("manip*.txt")}
        assert reach == manip and reach, s
    for name in HAPTIC_SETS:  # the six with-haptics sets hold the thesis' 200 demos each
        assert len(list((thesis_demos() / name).glob("*.txt"))) == 400, name


def test_every_shared_file_parses_and_round_trips_to_float32(tmp_path):
    files = sorted(f for s in _sets() for f in s.glob("*.txt"))
    assert len(files) >= 2400
    out = tmp_path / "x.txt"
    for f in files[::7]:  # a seventh of them keeps the test quick; the benchmark does all
        tf = read_thesis_file(f, expect_leading_zero=f.name.startswith("reach"))
        assert tf.rows.shape[1] == 21 and not tf.notes, (f, tf.notes)
        assert tf.rows[-1, 20] == 1.0
        write_thesis_file(out, tf.rows)
        back = read_thesis_file(out).rows
        np.testing.assert_array_equal(back.astype(np.float32), tf.rows.astype(np.float32))


def test_reach_files_start_with_the_zero_row():
    for f in sorted(f for s in _sets() for f in s.glob("reach1*.txt"))[::10]:
        assert not read_thesis_file(f).rows[0].any()


def test_nineteen_values_is_an_error_naming_file_and_line(tmp_path):
    p = _write(tmp_path / "manip8.txt", [_row(), _row(n=19), _row("1")])
    with pytest.raises(ThesisFormatError, match=r"manip8.txt:23: iteration has 19 values, expected 21"):
        read_thesis_file(p)


def test_non_numeric_token_is_an_error(tmp_path):
    r = _row()
    r[4] = "12,5"
    p = _write(tmp_path / "reach3.txt", [_row(), r])
    with pytest.raises(ThesisFormatError, match=r"reach3.txt:28: non-numeric token '12,5'"):
        read_thesis_file(p)
    r[4] = "nan"
    with pytest.raises(ThesisFormatError, match="non-finite"):
        read_thesis_file(_write(tmp_path / "reach4.txt", [r]))


def test_extra_dash_missing_flag_and_far_values_are_reported_not_dropped(tmp_path):
    far = _row()
    far[12] = "-20216"
    p = tmp_path / "reach136.txt"
    text = "\n".join(["-"] + _row() + ["-", "-"] + far + ["-"] + _row())  # an empty iteration, no final flag
    p.write_text(text)
    tf = read_thesis_file(p)
    assert len(tf.rows) == 3
    kinds = sorted(n.kind for n in tf.notes)
    assert kinds == ["channel_far_outside", "empty_iteration", "missing_final_flag"]
    assert all(n.path == str(p) and n.line > 0 for n in tf.notes)


def test_empty_file_is_zero_rows(tmp_path):
    p = tmp_path / "manip1.txt"
    p.write_text("")
    assert read_thesis_file(p).rows.shape == (0, 21)


def test_writer_is_atomic_and_keeps_crlf_readable(tmp_path):
    p = _write(tmp_path / "manip2.txt", [_row(), _row("1")])
    p.write_bytes(p.read_bytes().replace(b"\n", b"\r\n"))  # the Windows originals were CRLF
    tf = read_thesis_file(p)
    assert len(tf.rows) == 2
    write_thesis_file(tmp_path / "out.txt", tf.rows)
    assert not list(tmp_path.glob(".*.tmp"))
