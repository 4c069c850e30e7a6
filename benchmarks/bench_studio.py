"""Studio benchmark: scrubbing a 60 s clip — how many times a second the 3D view follows the playhead.

``python benchmarks/bench_studio.py [--seconds 60] [--scrub-s 10] [--json]``

A studio runs in this process on a temporary library holding one clip of ``--seconds`` s (the built-in
choreography through the pipeline, repeated to length), with a headless Chromium page connected (the system
chromium, WebGL by swiftshader). Three figures:

- ``server_updates_per_s``: the playhead moved to successive frames from Python (:meth:`Studio.goto`: sample
  the clip, forward kinematics, the body poses sent to the page) as fast as it goes, for ``--scrub-s`` s;
- ``page_scrub_updates_per_s``: the timeline slider dragged in the page with the mouse (back and forth across
  the track): each change travels to the server, which poses the robot and sends
  it back; counted as the 3D view's pose updates per second;
- ``page_frames_per_s``: frames the page drew meanwhile (requestAnimationFrame), which under software WebGL
  is bound by the renderer, not by the studio.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def long_clip(robot, seconds: float):  # type: ignore[no-untyped-def]
    from kinemimic.editing import concat
    from kinemimic.pipeline import Pipeline
    from kinemimic.sources.choreography import choreography

    m = Pipeline(robot).run(choreography()).motion
    out = m
    while out.duration_s < seconds:
        out = concat(out, m, 0.5)
    from kinemimic.editing import trim

    return trim(out, 0.0, seconds)


def main() -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="clip length (s)")
    ap.add_argument("--scrub-s", type=float, default=10.0, help="how long each scrub runs (s)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from kinemimic.robot import RobotModel
    from kinemimic.studio.app import Studio

    robot = RobotModel.load("mbot")
    clip = long_clip(robot, args.seconds)
    with tempfile.TemporaryDirectory() as lib:
        studio = Studio(robot, lib, port=0, sink="null")
        try:
            studio.library.save_clip("long", clip)
            studio._refresh_library(select="long")
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
                page = browser.new_page(viewport={"width": 800, "height": 500})
                page.set_default_timeout(120_000)
                page.goto(studio.url)
                page.get_by_role("button", name="Start live", exact=True).wait_for()
                time.sleep(2.0)

                # (1) from Python, as fast as it goes
                m = studio.motion
                n0, t0 = studio.view.updates, time.perf_counter()
                k = 0
                while time.perf_counter() - t0 < args.scrub_s:
                    studio.goto((k / m.fps) % m.duration_s)
                    k += 1
                server_rate = (studio.view.updates - n0) / (time.perf_counter() - t0)

                # (2) from the page: the slider held by its arrow key
                page.evaluate(
                    "() => { window.__frames = 0; const f = () => { window.__frames++; requestAnimationFrame(f); };"
                    " requestAnimationFrame(f); }"
                )
                thumb = page.get_by_role("slider").first
                thumb.scroll_into_view_if_needed()
                box = thumb.locator("xpath=..").bounding_box()
                y = box["y"] + box["height"] / 2
                f0 = page.evaluate("() => window.__frames")
                n0, t0 = studio.view.updates, time.perf_counter()
                presses = 0
                page.mouse.move(box["x"] + 2, y)
                page.mouse.down()
                while time.perf_counter() - t0 < args.scrub_s:
                    frac = (presses % 200) / 200
                    page.mouse.move(box["x"] + 2 + frac * (box["width"] - 4), y)
                    presses += 1
                page.mouse.up()
                time.sleep(0.5)
                elapsed = time.perf_counter() - t0
                page_rate = (studio.view.updates - n0) / elapsed
                frames = (page.evaluate("() => window.__frames") - f0) / elapsed
                browser.close()
        finally:
            studio.close()
    out = {
        "clip_s": round(clip.duration_s, 2),
        "frames": len(clip),
        "server_updates_per_s": round(server_rate, 1),
        "page_scrub_updates_per_s": round(page_rate, 1),
        "page_mouse_moves_per_s": round(presses / args.scrub_s, 1),
        "page_frames_per_s": round(frames, 1),
        "goal_updates_per_s": 30,
        "mesh_bodies": len(studio.view.bodies),
        "geoms": studio.view.geom_count,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
