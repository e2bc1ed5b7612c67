"""`i2pbench download` against a local HTTP server serving small archives in each dataset's real
structure: complete, resumed and restarted transfers, checksum mismatches, corrupt archives, offline
hosts, the licence-only datasets, and extracted folders that the converters read."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import socket
import zipfile
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from typer.testing import CliRunner

from download_fixtures import LocalServer, rgbdv2_archives, sevenscenes_archive, tgz_bytes, tum_archive, zip_bytes
from i2pbench.cli import app
from i2pbench.config import ConfigError
from i2pbench.convert import CONVERTERS
from i2pbench.download.config import FetchConfig
from i2pbench.download.report import size_text
from i2pbench.download.runner import download_dataset
from i2pbench.download.sources import download_sources

QUIET = FetchConfig(progress=False, timeout=10)
CHESS, FIRE = sevenscenes_archive("chess"), sevenscenes_archive("fire", sequences=1)


@pytest.fixture
def server():
    served = LocalServer({"chess.zip": CHESS, "fire.zip": FIRE, "rgbd_dataset_freiburg1_desk.tgz": tum_archive("freiburg1_desk"),
                          **rgbdv2_archives()})
    yield served
    served.close()


def closed_port_url() -> str:
    """A loopback URL nothing listens on (the port was bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}"


def one(results):
    assert len(results) == 1
    return results[0]


def test_sevenscenes_download_extracts_what_the_converter_reads(server, tmp_path):
    result = one(download_dataset(download_sources()["7scenes"], tmp_path, ["chess"], server.base_url, QUIET))
    assert (result.status, result.obtained, result.error) == ("extracted", "downloaded", "")
    assert server.state.requests == [("chess.zip", None)]  # only the scene asked for
    converter = CONVERTERS.get("7scenes")(tmp_path)
    assert converter.discover_scenes() == ["chess"]
    assert converter.scene_sequences("chess") == ["seq-01", "seq-02"]  # the nested seq-XX.zip unpacked
    assert [converter.split_of("chess", s) for s in ("seq-01", "seq-02")] == ["test", "train"]
    refs = converter.frame_refs("chess", "seq-02")
    assert [r.frame for r in refs] == [0, 1, 2]
    assert Path(refs[1].files["image"]).read_bytes() == b"chess seq-02/frame-000001 colour"
    assert sorted(p.name for p in (tmp_path / "chess").iterdir()) == ["TestSplit.txt", "TrainSplit.txt", "seq-01", "seq-02"]
    record = json.loads((tmp_path / "downloads" / "checksums.json").read_text())
    assert record == {f"{server.base_url}/chess.zip": {"file": "chess.zip", "size": len(CHESS), "sha256": hashlib.sha256(CHESS).hexdigest()}}
    assert (tmp_path / "downloads" / "chess.zip").read_bytes() == CHESS
    assert sorted(p.name for p in (tmp_path / "downloads").iterdir()) == ["checksums.json", "chess.zip"]  # no staging, no .part


def test_rerun_skips_what_is_extracted_and_reports_it(server, tmp_path):
    download_dataset(download_sources()["7scenes"], tmp_path, ["chess"], server.base_url, QUIET)
    (tmp_path / "downloads" / "chess.zip").unlink()  # even without the archive, the folder counts
    before = len(server.state.requests)
    out = CliRunner().invoke(app, ["download", "7scenes", "--to", str(tmp_path), "--scenes", "chess", "--base-url", server.base_url, "--quiet"])
    assert out.exit_code == 0, out.output
    assert "already extracted (skipped)" in out.stdout
    assert f"i2pbench prepare 7scenes --raw {tmp_path}" in out.stdout
    assert len(server.state.requests) == before


def test_tum_sequence_extracts_what_the_converter_reads(server, tmp_path):
    result = one(download_dataset(download_sources()["tum"], tmp_path, ["freiburg1_desk"], server.base_url, QUIET))
    assert result.status == "extracted"
    converter = CONVERTERS.get("tum")(tmp_path)
    assert converter.discover_scenes() == ["freiburg1_desk"]
    refs = converter.frame_refs("freiburg1_desk", "freiburg1_desk")
    assert len(refs) == 3
    assert all("depth" in r.files and r.info["pose"] == [0.1, 0.2, 0.3, 0, 0, 0, 1] for r in refs)
    assert converter.camera("freiburg1_desk")[0][0, 0] == 517.3  # freiburg1 intrinsics from the folder name


def test_rgbdv2_both_archives_make_one_layout(server, tmp_path):
    results = download_dataset(download_sources()["rgbdv2"], tmp_path, None, server.base_url, QUIET)
    assert [(r.archive.scene, r.status) for r in results] == [("imgs", "extracted"), ("pc", "extracted")]
    converter = CONVERTERS.get("rgbdv2")(tmp_path)
    assert converter.discover_scenes() == ["scene_01", "scene_02"]
    refs = converter.frame_refs("scene_02", "scene_02")
    assert [r.info["pose"] for r in refs] == [[1, 0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0.1, 0, 0]]
    assert converter.pc_file("scene_02", "ply").is_file()


def test_rgbdv2_scenes_option_says_there_are_two_archives(tmp_path):
    with pytest.raises(ConfigError, match="two archives that each hold all 14 scenes"):
        download_dataset(download_sources()["rgbdv2"], tmp_path, ["scene_01"])
    out = CliRunner().invoke(app, ["download", "rgbdv2", "--to", str(tmp_path), "--scenes", "scene_01"])
    assert out.exit_code == 2
    assert "--scenes does not apply" in out.stderr


def test_unknown_scene_lists_the_known_ones(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown scene 'kitchen'; known: chess, fire, heads, office, pumpkin, redkitchen, stairs$"):
        download_dataset(download_sources()["7scenes"], tmp_path, ["chess", "kitchen"])
    assert not tmp_path.joinpath("downloads").exists()


def test_interrupted_transfer_resumes_with_a_range_request(server, tmp_path):
    server.state.drop_after = 1000
    result = one(download_dataset(download_sources()["7scenes"], tmp_path, ["chess"], server.base_url, QUIET))
    assert (result.status, result.obtained) == ("extracted", "resumed")
    assert server.state.requests == [("chess.zip", None), ("chess.zip", "bytes=1000-")]
    assert (tmp_path / "downloads" / "chess.zip").read_bytes() == CHESS
    assert CONVERTERS.get("7scenes")(tmp_path).scene_sequences("chess") == ["seq-01", "seq-02"]


def test_broken_off_download_is_resumed_by_the_next_run(server, tmp_path):
    server.state.drop_after = 700
    args = ["download", "7scenes", "--to", str(tmp_path), "--scenes", "chess", "--base-url", server.base_url, "--quiet", "--attempts", "1"]
    first = CliRunner().invoke(app, args)
    part = tmp_path / "downloads" / "chess.zip.part"
    assert first.exit_code == 1
    assert f"{part} keeps 700 bytes: re-run to resume" in first.stderr
    assert part.read_bytes() == CHESS[:700]
    second = CliRunner().invoke(app, args)
    assert second.exit_code == 0, second.output
    assert server.state.requests[-1] == ("chess.zip", "bytes=700-")
    assert (tmp_path / "downloads" / "chess.zip").read_bytes() == CHESS
    assert not part.exists()


def test_server_ignoring_ranges_restarts_cleanly(server, tmp_path):
    server.state.ranges = False
    part = tmp_path / "downloads" / "chess.zip.part"
    part.parent.mkdir()
    part.write_bytes(b"x" * 500)  # a partial file the server cannot continue
    result = one(download_dataset(download_sources()["7scenes"], tmp_path, ["chess"], server.base_url, QUIET))
    assert (result.status, result.obtained) == ("extracted", "downloaded")
    assert server.state.requests == [("chess.zip", "bytes=500-")]  # asked to resume, got the whole file
    assert (tmp_path / "downloads" / "chess.zip").read_bytes() == CHESS


def test_whole_partial_file_is_accepted_on_416(server, tmp_path):
    part = tmp_path / "downloads" / "chess.zip.part"
    part.parent.mkdir()
    part.write_bytes(CHESS)  # a run stopped after the last byte, before the check
    result = one(download_dataset(download_sources()["7scenes"], tmp_path, ["chess"], server.base_url, QUIET))
    assert (result.status, result.obtained) == ("extracted", "resumed")
    assert server.state.requests == [("chess.zip", f"bytes={len(CHESS)}-")]


def test_declared_checksum_mismatch_fails_and_deletes_the_download(server, tmp_path):
    wrong = dataclasses.replace(download_sources()["7scenes"], archives=(dataclasses.replace(download_sources()["7scenes"].archives[0], sha256="ab" * 32),))
    result = one(download_dataset(wrong, tmp_path, ["chess"], server.base_url, QUIET))
    assert result.status == "failed"
    assert f"{tmp_path / 'downloads' / 'chess.zip'}.part (from {server.base_url}/chess.zip): SHA-256 {hashlib.sha256(CHESS).hexdigest()}, {'ab' * 32} declared" in result.error
    assert "the download was deleted: re-run to fetch it again" in result.error
    assert not (tmp_path / "chess").exists()
    assert sorted(p.name for p in (tmp_path / "downloads").iterdir()) == []


def test_later_download_is_checked_against_the_recorded_checksum(server, tmp_path):
    download_dataset(download_sources()["7scenes"], tmp_path, ["chess"], server.base_url, QUIET, remove_archives=True)
    assert not (tmp_path / "downloads" / "chess.zip").exists()
    recorded = (tmp_path / "downloads" / "checksums.json").read_text()
    (tmp_path / "chess").rename(tmp_path / "chess-old")
    server.state.files["chess.zip"] = sevenscenes_archive("chess", frames=4)  # the host now serves other bytes
    result = one(download_dataset(download_sources()["7scenes"], tmp_path, ["chess"], server.base_url, QUIET))
    assert result.status == "failed"
    assert f"{len(server.state.files['chess.zip'])} bytes, {len(CHESS)} recorded in" in result.error
    assert (tmp_path / "downloads" / "checksums.json").read_text() == recorded
    assert not (tmp_path / "chess").exists()


def corrupt(data: bytes) -> bytes:
    """`data` with 64 bytes in the middle inverted (a member's compressed data: CRC or inflate error)."""
    middle = len(data) // 2
    return data[:middle] + bytes(b ^ 0xFF for b in data[middle:middle + 64]) + data[middle + 64:]


@pytest.mark.parametrize("which", ["outer", "nested"])
def test_corrupt_archive_names_the_file_and_keeps_what_was_good(server, tmp_path, which):
    download_dataset(download_sources()["7scenes"], tmp_path, ["fire"], server.base_url, QUIET)
    fire_files = sorted(p.relative_to(tmp_path) for p in (tmp_path / "fire").rglob("*"))
    if which == "outer":
        server.state.files["chess.zip"] = corrupt(CHESS)
        named = f"{tmp_path / 'downloads' / 'chess.zip'}: corrupt archive"
    else:
        with zipfile.ZipFile(io.BytesIO(CHESS)) as outer:
            files = {n: outer.read(n) for n in outer.namelist()}
        files["chess/seq-02.zip"] = corrupt(files["chess/seq-02.zip"])
        server.state.files["chess.zip"] = zip_bytes(files)
        named = f"{tmp_path / 'downloads' / 'chess.zip'} > chess/seq-02.zip: corrupt archive"
    results = download_dataset(download_sources()["7scenes"], tmp_path, ["chess", "fire"], server.base_url, QUIET)
    assert [(r.archive.scene, r.status) for r in results] == [("chess", "failed"), ("fire", "present")]
    assert named in results[0].error
    assert not (tmp_path / "chess").exists()  # nothing half-extracted
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "fire").rglob("*")) == fire_files
    assert sorted(p.name for p in (tmp_path / "downloads").iterdir()) == ["checksums.json", "fire.zip"]  # no staging left
    assert f"{server.base_url}/chess.zip" not in json.loads((tmp_path / "downloads" / "checksums.json").read_text())


def test_failure_to_move_into_place_keeps_the_good_download(server, tmp_path):
    (tmp_path / "rgbd-scenes-v2").write_text("a file where the dataset folder goes")
    results = download_dataset(download_sources()["rgbdv2"], tmp_path, None, server.base_url, QUIET)
    assert [r.status for r in results] == ["failed", "failed"]
    assert results[0].error.startswith(f"{tmp_path / 'downloads' / 'rgbd-scenes-v2_imgs.zip'}: cannot move the extracted folder to "
                                       f"{tmp_path / 'rgbd-scenes-v2' / 'imgs'}")
    assert (tmp_path / "downloads" / "rgbd-scenes-v2_imgs.zip").read_bytes() == server.state.files["rgbd-scenes-v2_imgs.zip"]
    assert not (tmp_path / "downloads" / "checksums.json").exists()  # recorded only once extracted


TUM_DESK = tum_archive("freiburg1_desk")


@pytest.mark.parametrize("dataset, scene, name, data", [
    (download_sources()["7scenes"], "chess", "chess.zip", corrupt(CHESS)),
    (download_sources()["tum"], "freiburg1_desk", "rgbd_dataset_freiburg1_desk.tgz", TUM_DESK[: len(TUM_DESK) // 2]),  # truncated
])
def test_corrupt_file_placed_by_hand_is_kept(tmp_path, dataset, scene, name, data):
    placed = tmp_path / "downloads" / name
    placed.parent.mkdir()
    placed.write_bytes(data)
    result = one(download_dataset(dataset, tmp_path, [scene], closed_port_url(), QUIET))
    assert result.status == "failed"
    assert result.error.startswith(f"{placed}: corrupt archive")
    assert result.error.endswith(f"; delete {placed} to download it again")
    assert placed.read_bytes() == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["downloads"]


def test_unsafe_member_is_refused(tmp_path):
    (tmp_path / "downloads").mkdir()
    (tmp_path / "downloads" / "rgbd_dataset_freiburg1_desk.tgz").write_bytes(
        tgz_bytes({"rgbd_dataset_freiburg1_desk/rgb.txt": b"", "../escaped.txt": b"x"}))
    result = one(download_dataset(download_sources()["tum"], tmp_path, ["freiburg1_desk"], closed_port_url(), QUIET))
    assert "member '../escaped.txt' would land outside the extraction folder" in result.error
    assert not (tmp_path / "escaped.txt").exists() and not (tmp_path / "downloads" / "escaped.txt").exists()


def test_http_error_names_the_url(server, tmp_path):
    del server.state.files["fire.zip"]
    result = one(download_dataset(download_sources()["7scenes"], tmp_path, ["fire"], server.base_url, QUIET))
    assert result.error == f"{server.base_url}/fire.zip: HTTP 404 Not Found"


def test_offline_names_host_and_url_and_the_hand_download_then_extracts_it(server, tmp_path):
    offline = closed_port_url()
    out = CliRunner().invoke(app, ["download", "7scenes", "--to", str(tmp_path), "--scenes", "chess,fire", "--base-url", offline, "--quiet"])
    assert out.exit_code == 1
    errors = [line for line in out.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 2
    assert errors[0].startswith("error: cannot reach 127.0.0.1 (")
    assert f"for {offline}/chess.zip: if this machine is offline, download that file by hand to {tmp_path / 'downloads' / 'chess.zip'} and re-run" in errors[0]
    assert "not tried: it could not be reached for an earlier archive" in errors[1]
    (tmp_path / "downloads" / "chess.zip").write_bytes(CHESS)  # the user fetched it elsewhere
    rerun = CliRunner().invoke(app, ["download", "7scenes", "--to", str(tmp_path), "--scenes", "chess", "--quiet"],
                               env={"I2PBENCH_DOWNLOAD_BASE": offline})  # the base URL from the environment
    assert rerun.exit_code == 0, rerun.output
    assert "local file" in rerun.stdout
    assert list(json.loads((tmp_path / "downloads" / "checksums.json").read_text())) == [f"{offline}/chess.zip"]
    assert CONVERTERS.get("7scenes")(tmp_path).discover_scenes() == ["chess"]


@pytest.mark.parametrize("dataset, expected", [
    ("scannet", ["scannet@googlegroups.com", "download-scannet.py", "RAW/scans/scene0000_00/scene0000_00.sens",
                 "i2pbench prepare scannet --raw RAW/scans"]),
    ("kitti", ["eval_odometry.php", "data_odometry_velodyne.zip", "data_odometry_calib.zip", "RAW/dataset/sequences/00/velodyne/",
               "RAW/dataset/poses/00.txt", "i2pbench prepare kitti --raw RAW"]),
])
def test_licensed_datasets_print_the_steps_and_download_nothing(tmp_path, dataset, expected):
    out = CliRunner().invoke(app, ["download", dataset, "--to", str(tmp_path / "raw")])
    assert out.exit_code == 0
    assert "needs a licence agreement" in out.stdout
    assert all(text in out.stdout for text in expected), out.stdout
    assert not (tmp_path / "raw").exists()


def test_list_shows_scenes_urls_and_recorded_sizes(server, tmp_path):
    listed = CliRunner().invoke(app, ["download", "tum", "--list"])
    assert listed.exit_code == 0
    rows = [line for line in listed.stdout.splitlines() if line.startswith("freiburg")]
    assert len(rows) == 47
    assert "https://cvg.cit.tum.de/rgbd/dataset/freiburg1/rgbd_dataset_freiburg1_desk.tgz" in listed.stdout
    download_dataset(download_sources()["7scenes"], tmp_path, ["fire"], server.base_url, QUIET)
    local = CliRunner().invoke(app, ["download", "7scenes", "--list", "--to", str(tmp_path), "--base-url", server.base_url])
    fire = next(line for line in local.stdout.splitlines() if line.startswith("fire"))
    assert f"{size_text(len(FIRE))} (recorded)" in fire and fire.endswith("extracted")
    chess = next(line for line in local.stdout.splitlines() if line.startswith("chess"))
    assert "unknown" in chess and "extracted" not in chess


def test_unknown_dataset_and_missing_to_are_usage_errors():
    unknown = CliRunner().invoke(app, ["download", "nyu"])
    assert unknown.exit_code == 2 and "known: 7scenes, kitti, rgbdv2, scannet, tum" in unknown.stderr
    missing = CliRunner().invoke(app, ["download", "tum"])
    assert missing.exit_code == 2 and "--to RAW is required" in missing.stderr


def test_shipped_urls_are_the_official_hosts():
    hosts = {"7scenes": "download.microsoft.com", "tum": "cvg.cit.tum.de", "rgbdv2": "rgbd-dataset.cs.washington.edu"}
    for name, host in hosts.items():
        archives = download_sources()[name].archives
        assert {urlsplit(a.url).hostname for a in archives} == {host}
        assert len({a.filename for a in archives}) == len({a.dest for a in archives}) == len(archives)
    for archive in download_sources()["tum"].archives:  # .../freiburgN/rgbd_dataset_freiburgN_<name>.tgz
        number = archive.scene[len("freiburg")]
        assert archive.url == f"https://cvg.cit.tum.de/rgbd/dataset/freiburg{number}/rgbd_dataset_{archive.scene}.tgz"
