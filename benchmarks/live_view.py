"""The live page's frame rate: frames a browser receives per second from ``hecal view``.

Serves :func:`hecal.jobs.view.run_view` on a free port and fetches ``/frame.jpg?after=N`` the way the
page does (each request waits for a frame newer than the last one received), for ``--seconds``;
prints the frames received per second, the frames hecal measured per second (grab, detect, the
start-view check, draw, JPEG) and the mean JPEG size. Run: ``python benchmarks/live_view.py
[--camera sim://] [--seconds 10]`` (any camera URI; a camera without a world needs ``--target``).
"""

from __future__ import annotations

import argparse
import json
import threading
import time
import urllib.request

from hecal.jobs.view import run_view


def _status(url: str) -> dict:
    with urllib.request.urlopen(url + "status.json", timeout=10) as answer:
        return json.loads(answer.read())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--camera", default="sim://")
    parser.add_argument("--robot", default=None)
    parser.add_argument("--target", default=None)
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    served, stop, where = threading.Event(), threading.Event(), {}

    def serving(url: str) -> None:
        where["url"] = url
        served.set()

    def view() -> None:
        try:
            run_view(args.camera, robot=args.robot, target=args.target, port=0, stop=stop, on_serving=serving)
        except Exception as exc:  # noqa: BLE001 - told below
            where["error"] = exc
            served.set()

    thread = threading.Thread(target=view, daemon=True)
    thread.start()
    served.wait(60)
    if "url" not in where:
        raise SystemExit(f"error: {where.get('error', 'the view did not start within 60 s')}")
    url, seq, received, sizes = where["url"], -1, 0, []
    deadline = time.monotonic() + 60
    while _status(url)["seq"] < 2 and time.monotonic() < deadline:  # the first frames
        time.sleep(0.1)
    started = time.monotonic()
    while time.monotonic() - started < args.seconds:
        with urllib.request.urlopen(f"{url}frame.jpg?after={seq}", timeout=10) as answer:
            number, body = int(answer.headers["X-Frame-Seq"]), answer.read()
        if number > seq:
            seq, received = number, received + 1
            sizes.append(len(body))
    elapsed = time.monotonic() - started
    status = _status(url)
    stop.set()
    thread.join(30)
    print(f"camera {args.camera}: {received / elapsed:.1f} frames/s received over {elapsed:.1f} s, hecal measured "
          f"{status['frames_per_s']:.1f} frames/s, JPEG {sum(sizes) / max(len(sizes), 1) / 1e3:.0f} kB; last view: "
          f"{status['verdict']}")


if __name__ == "__main__":
    main()
