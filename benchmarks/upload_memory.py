"""Peak memory of the API process while a 1 GiB study upload streams in, against Starlette's form parser.

    .venv/bin/python benchmarks/upload_memory.py [--gib 1.0]

Starts the real API under uvicorn (SQLite, the local Redis as broker) and, as the reference, a
minimal app whose route reads the same body with Starlette's ``request.form()`` (the standard
FastAPI ``UploadFile`` path, which spools parts to temporary files). Each server gets a valid raw
NRRD of the given size, generated on the fly by the client, so neither side ever holds it; the
server's resident memory (RSS) is sampled every 20 ms. Results go to
benchmarks/results/upload_memory.json. Goal: API peak under 200 MB.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import psutil
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.routing import Route

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import save  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BOUNDARY = "ivcbenchmarkboundary7d1c"
TOKEN = "bench-token-0001"
CHUNK = 1 << 20


async def _reference_upload(request: Request) -> JSONResponse:
    form = await request.form(max_part_size=1 << 40)
    sizes = []
    for value in form.values():
        if hasattr(value, "file"):
            value.file.seek(0, os.SEEK_END)
            sizes.append(value.file.tell())
    await form.close()
    return JSONResponse({"sizes": sizes}, status_code=201)


reference_app = Starlette(routes=[Route("/upload", _reference_upload, methods=["POST"])])


def nrrd_header(voxels_k: int) -> bytes:
    return (
        "NRRD0004\ntype: int16\ndimension: 3\nspace: left-posterior-superior\n"
        f"sizes: 1024 512 {voxels_k}\nspace directions: (0.5,0,0) (0,0.5,0) (0,0,0.5)\n"
        "kinds: domain domain domain\nendian: little\nencoding: raw\nspace origin: (0,0,0)\n\n"
    ).encode()


def multipart_body(size_bytes: int):
    """(content length, iterator of chunks) of a form with one raw NRRD of about ``size_bytes``."""
    slices = max(1, size_bytes // (1024 * 512 * 2))
    header = nrrd_header(slices)
    data_bytes = slices * 1024 * 512 * 2
    opening = (f"--{BOUNDARY}\r\nContent-Disposition: form-data; name=\"files\"; filename=\"big.nrrd\"\r\n"
               "Content-Type: application/octet-stream\r\n\r\n").encode() + header
    closing = f"\r\n--{BOUNDARY}--\r\n".encode()

    def chunks():
        yield opening
        zero = bytes(CHUNK)
        remaining = data_bytes
        while remaining:
            step = min(CHUNK, remaining)
            yield zero[:step]
            remaining -= step
        yield closing

    return len(opening) + data_bytes + len(closing), chunks()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def serve(app: str, port: int, env: dict, app_dir: Path) -> subprocess.Popen:
    process = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", app, "--host", "127.0.0.1", "--port", str(port), "--app-dir", str(app_dir),
         "--log-level", "warning"], cwd=ROOT, env=env)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            httpx.get(f"http://127.0.0.1:{port}/", timeout=0.5)
            return process
        except httpx.TransportError:
            time.sleep(0.2)
    process.kill()
    raise RuntimeError(f"{app} did not start")


def measure(process: subprocess.Popen, url: str, size_bytes: int, headers: dict) -> dict:
    server = psutil.Process(process.pid)
    idle = server.memory_info().rss
    peak = [idle]
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            peak[0] = max(peak[0], server.memory_info().rss)
            time.sleep(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    length, body = multipart_body(size_bytes)
    start = time.perf_counter()
    response = httpx.post(url, content=body, timeout=600, headers={
        **headers, "Content-Type": f"multipart/form-data; boundary={BOUNDARY}", "Content-Length": str(length)})
    seconds = time.perf_counter() - start
    done.set()
    sampler.join()
    if response.status_code != 201:
        raise RuntimeError(f"{url} answered {response.status_code}: {response.text[:300]}")
    return {"body_bytes": length, "idle_rss_mb": round(idle / 1e6, 1), "peak_rss_mb": round(peak[0] / 1e6, 1),
            "growth_mb": round((peak[0] - idle) / 1e6, 1), "seconds": round(seconds, 2),
            "throughput_mb_s": round(length / seconds / 1e6, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gib", type=float, default=1.0, help="upload size in GiB")
    args = parser.parse_args()
    size = int(args.gib * 2**30)
    results = {}
    with tempfile.TemporaryDirectory(dir=ROOT / "var" if (ROOT / "var").is_dir() else None) as data_dir:
        env = {**os.environ, "IVC_DATA_DIR": data_dir, "IVC_API_TOKENS": f"bench:{TOKEN}",
               "IVC_MAX_UPLOAD_BYTES": str(size + (64 << 20)), "TMPDIR": data_dir}
        for name, app, app_dir, url_path, headers in (
            ("api", "services.api.main:app", ROOT, "/v1/studies", {"Authorization": f"Bearer {TOKEN}"}),
            ("reference_starlette_form", "upload_memory:reference_app", ROOT / "benchmarks", "/upload", {}),
        ):
            port = free_port()
            process = serve(app, port, env, app_dir)
            try:
                results[name] = measure(process, f"http://127.0.0.1:{port}{url_path}", size, headers)
            finally:
                process.terminate()
                process.wait(timeout=20)
            print(name, results[name], flush=True)
    api, reference = results["api"], results["reference_starlette_form"]
    payload = {"upload_gib": args.gib, "goal_peak_rss_mb": 200, **results,
               "ratio_peak_rss": round(api["peak_rss_mb"] / reference["peak_rss_mb"], 2),
               "ratio_seconds": round(api["seconds"] / reference["seconds"], 2)}
    print(f"written {save('upload_memory', payload)}")


if __name__ == "__main__":
    main()
