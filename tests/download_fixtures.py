"""Small archives in the real structure of each dataset's downloads, and a local HTTP server that
serves them (with or without range requests), can break a transfer off part way, and logs every request."""

from __future__ import annotations

import io
import re
import tarfile
import threading
import zipfile
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

POSE_4X4 = "1.0000000e+000\t0.0000000e+000\t0.0000000e+000\t0.0000000e+000\t\r\n" * 4


def zip_bytes(files: dict[str, bytes]) -> bytes:
    """A deflated zip of `files` (archive path -> content)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def tgz_bytes(files: dict[str, bytes]) -> bytes:
    """A gzipped tar of `files` (archive path -> content)."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as archive:
        for name, data in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            archive.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


def sevenscenes_archive(scene: str, sequences: int = 2, frames: int = 3) -> bytes:
    """`<scene>.zip` as Microsoft ships it: `<scene>/{TrainSplit.txt, TestSplit.txt, seq-XX.zip}`, each
    `seq-XX.zip` holding `seq-XX/frame-XXXXXX.{color.png, depth.png, pose.txt}`; odd sequences test."""
    files = {
        f"{scene}/TrainSplit.txt": "".join(f"sequence{k}\r\n" for k in range(2, sequences + 1, 2)).encode(),
        f"{scene}/TestSplit.txt": "".join(f"sequence{k}\r\n" for k in range(1, sequences + 1, 2)).encode(),
    }
    for k in range(1, sequences + 1):
        seq = f"seq-{k:02d}"
        frames_of = {}
        for i in range(frames):
            stem = f"{seq}/frame-{i:06d}"
            frames_of.update({f"{stem}.color.png": f"{scene} {stem} colour".encode(),
                              f"{stem}.depth.png": f"{scene} {stem} depth".encode(), f"{stem}.pose.txt": POSE_4X4.encode()})
        files[f"{scene}/{seq}.zip"] = zip_bytes(frames_of)
    return zip_bytes(files)


def tum_archive(sequence: str, frames: int = 3) -> bytes:
    """`rgbd_dataset_<sequence>.tgz`: `rgbd_dataset_<sequence>/{rgb.txt, depth.txt, groundtruth.txt,
    rgb/<ts>.png, depth/<ts>.png}`, depth 10 ms after each colour frame, ground truth at 100 Hz."""
    root = f"rgbd_dataset_{sequence}"
    header = "# file list\n# comment\n# timestamp filename\n"
    rgb = [1305031102.175304 + 0.1 * i for i in range(frames)]
    depth = [t + 0.01 for t in rgb]
    files = {
        f"{root}/rgb.txt": (header + "".join(f"{t:.6f} rgb/{t:.6f}.png\n" for t in rgb)).encode(),
        f"{root}/depth.txt": (header + "".join(f"{t:.6f} depth/{t:.6f}.png\n" for t in depth)).encode(),
        f"{root}/groundtruth.txt": ("# ground truth\n# file\n# timestamp tx ty tz qx qy qz qw\n"
                                    + "".join(f"{rgb[0] - 0.5 + 0.01 * k:.4f} 0.1 0.2 0.3 0 0 0 1\n" for k in range(30 * frames + 60))).encode(),
    }
    files.update({f"{root}/rgb/{t:.6f}.png": f"colour {t:.6f}".encode() for t in rgb})
    files.update({f"{root}/depth/{t:.6f}.png": f"depth {t:.6f}".encode() for t in depth})
    return tgz_bytes(files)


def rgbdv2_archives(scenes: int = 2, frames: int = 2) -> dict[str, bytes]:
    """The two RGB-D Scenes v2 downloads: `rgbd-scenes-v2_imgs.zip` (`rgbd-scenes-v2/imgs/scene_XX/
    NNNNN-{color,depth}.png`) and `rgbd-scenes-v2_pc.zip` (`rgbd-scenes-v2/pc/XX.{ply,label,pose}`)."""
    imgs, pc = {}, {}
    for s in range(1, scenes + 1):
        for i in range(frames):
            for kind in ("color", "depth"):
                imgs[f"rgbd-scenes-v2/imgs/scene_{s:02d}/{i:05d}-{kind}.png"] = f"scene {s} frame {i} {kind}".encode()
        pc[f"rgbd-scenes-v2/pc/{s:02d}.pose"] = "".join(f"1 0 0 0 {0.1 * i:g} -0 -0 \n" for i in range(frames)).encode()
        pc[f"rgbd-scenes-v2/pc/{s:02d}.ply"] = b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n"
        pc[f"rgbd-scenes-v2/pc/{s:02d}.label"] = b"0\n"
    return {"rgbd-scenes-v2_imgs.zip": zip_bytes(imgs), "rgbd-scenes-v2_pc.zip": zip_bytes(pc)}


@dataclass
class ServerState:
    """What the test server serves and how. files: name -> bytes, served at /<name>; ranges: answer
    `Range: bytes=N-` with 206 (else ignore it and send 200); drop_after: the next transfer sends this
    many body bytes of the announced length and closes the connection; requests: (name, Range header)."""

    files: dict[str, bytes]
    ranges: bool = True
    drop_after: int | None = None
    requests: list[tuple[str, str | None]] = field(default_factory=list)


class _Handler(BaseHTTPRequestHandler):
    def do_GET(self) -> None:
        state: ServerState = self.server.state
        name, asked = self.path.lstrip("/"), self.headers.get("Range")
        state.requests.append((name, asked))
        body = state.files.get(name)
        if body is None:
            self.send_error(404)
            return
        start = int(re.fullmatch(r"bytes=(\d+)-", asked).group(1)) if asked and state.ranges else 0
        if start >= len(body) and asked and state.ranges:
            self.send_response(416)
            self.send_header("Content-Range", f"bytes */{len(body)}")
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        self.send_response(206 if start else 200)
        if start:
            self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
        self.send_header("Content-Length", str(len(body) - start))
        self.end_headers()
        payload = body[start:]
        if state.drop_after is not None:
            payload, state.drop_after = payload[: state.drop_after], None
        self.wfile.write(payload)

    def log_message(self, format: str, *args) -> None:  # keep the test output clean
        pass


class LocalServer:
    """A ThreadingHTTPServer on 127.0.0.1 in a daemon thread; `base_url` serves `state.files`."""

    def __init__(self, files: dict[str, bytes]):
        self.state = ServerState(dict(files))
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
        self._server.state = self.state
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
        self._thread.start()
        self.base_url = f"http://127.0.0.1:{self._server.server_address[1]}"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join()
