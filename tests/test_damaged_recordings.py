"""Damaged recordings: the one reader reads every intact chunk (through the summary's chunk index when it is valid,
else by scanning to the next valid chunk), the tools say what was lost and exit 1, and ``vsp recover`` writes a
valid, indexed file with everything intact."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
from mcap.reader import make_reader

from vsp.cli import main
from vsp.recorder.reader import McapReader
from vsp.recorder.validate import scan

IBVS = Path(__file__).resolve().parent.parent / "recordings" / "ibvs.mcap"  # 251 rendered frames


def _chunks(path: Path) -> list:
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def _read(path: Path) -> McapReader:
    reader = McapReader(path)
    for _ in reader.messages():
        pass
    reader.close()
    return reader


def _damaged(tmp_path: Path, name: str, change) -> Path:  # type: ignore[no-untyped-def]
    data = bytearray(IBVS.read_bytes())
    change(data)
    p = tmp_path / name
    p.write_bytes(bytes(data))
    return p


@pytest.fixture
def middle_chunk_damaged(tmp_path: Path) -> Path:
    """16 bytes zeroed in the middle of the recording (inside one chunk)."""

    def zero(d: bytearray) -> None:
        m = len(d) // 2
        d[m : m + 16] = bytes(16)

    return _damaged(tmp_path, "zeroed.mcap", zero)


def test_reading_resumes_at_the_next_chunk_of_the_summary_index(middle_chunk_damaged):
    full, part = _read(IBVS), _read(middle_chunk_damaged)
    assert len(part.damages) == 1 and part.damages[0].kind == "corrupted"
    damage = part.damages[0]
    later = [c.chunk_start_offset for c in _chunks(IBVS) if c.chunk_start_offset > damage.offset]
    assert damage.resumed_at == later[0]
    assert len(part.chunks) == len(full.chunks) - 1 and part.lost_chunks() == 1
    assert part.lost_messages() == full.messages_read - part.messages_read > 0


def test_without_a_valid_summary_a_forward_scan_finds_the_next_valid_chunk(tmp_path):
    def zero_and_break_summary(d: bytearray) -> None:
        m = len(d) // 2
        d[m : m + 16] = bytes(16)
        d[-20] ^= 0xFF  # the footer: the summary's CRC fails, its index is not used

    bad = _damaged(tmp_path, "both.mcap", zero_and_break_summary)
    reader = _read(bad)
    assert reader.index() is None
    assert len(reader.damages) == 1 and reader.damages[0].resumed_at is not None
    assert len(reader.chunks) == len(_chunks(IBVS)) - 1  # every chunk but the damaged one


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_mcap_magic_followed_by_random_bytes_is_corrupted_not_truncated(tmp_path, seed, capsys):
    bad = tmp_path / "random.mcap"
    bad.write_bytes(IBVS.read_bytes()[:8] + random.Random(seed).randbytes(50_000))
    assert main(["check", str(bad)]) == 1
    assert "CORRUPTED" in capsys.readouterr().out


def test_a_file_cut_before_its_end_is_truncated(tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(IBVS.read_bytes()[: IBVS.stat().st_size // 2])
    assert main(["check", str(cut)]) == 1
    assert "TRUNCATED" in capsys.readouterr().out


def test_trajectories_reads_past_the_damage_and_counts_the_frames_lost(middle_chunk_damaged, capsys):
    assert main(["trajectories", str(middle_chunk_damaged), "--json"]) == 1
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["read"]["frames_lost"] == 251 - out["frames"] and 0 < out["read"]["frames_lost"] < 10
    assert out["read"]["damages"][0]["resumed_at"] is not None
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "frame(s) lost" in err[0]


@pytest.mark.parametrize("fraction", [0.99, 0.999])
def test_replay_of_a_file_cut_near_its_end_exits_1_with_one_line(tmp_path, fraction, capsys):
    data = IBVS.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    assert main(["replay", str(cut), "--json"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vsp replay: recording")


def test_recover_writes_a_valid_indexed_file_with_everything_intact(middle_chunk_damaged, tmp_path, capsys):
    out = tmp_path / "recovered.mcap"
    assert main(["recover", str(middle_chunk_damaged), str(out), "--json"]) == 1
    result = json.loads(capsys.readouterr().out)
    damaged = _read(middle_chunk_damaged)
    assert result["messages"] == damaged.messages_read and result["messages_lost"] == damaged.lost_messages() > 0
    assert result["chunks_lost"] == 1 and len(result["damaged_regions"]) == 1
    with open(out, "rb") as f:  # mcap's own reader: a summary with a chunk index and statistics
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.chunk_indexes
    assert summary.statistics.message_count == damaged.messages_read
    report = scan(out)
    assert report.ok, report.problems
    assert report.recovered is not None and report.recovered["messages_lost"] == str(result["messages_lost"])
    # What was recovered reads as the damaged file did, with no damage left.
    assert main(["trajectories", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 251 - damaged.lost_messages() // 10


def test_recover_of_an_intact_file_loses_nothing_and_exits_0(tmp_path, capsys):
    out = tmp_path / "copy.mcap"
    assert main(["recover", str(IBVS), str(out)]) == 0
    assert "nothing lost" in capsys.readouterr().out
    assert scan(out).ok and scan(out).messages == scan(IBVS).messages


def test_recover_refuses_a_file_that_is_not_mcap_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "notes.txt"
    bad.write_text("not a recording")
    out = tmp_path / "out.mcap"
    assert main(["recover", str(bad), str(out)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
