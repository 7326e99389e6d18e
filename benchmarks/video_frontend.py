"""Video front-end on every clip in ../shared/data/videos: detection share, keypoint confidence, camera motion
(static vs moving, against PROVENANCE.md), and throughput per step. Prints a Markdown table.

    nice python benchmarks/video_frontend.py [--sheets DIR] [--json FILE] [--end S]

Throughput is frames per wall-clock second of each step on this machine (2 shared cores); "720p" rows are the
1280x720 clips. Frames are downscaled to 640 px on the long side for detection and odometry (the default).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from diffopt_core.video.decode import DecodeConfig
from diffopt_core.video.contact_sheet import write_contact_sheet
from diffopt_core.video.track import TrackConfig, track_video_detailed

DATA = Path(os.environ.get("DIFFOPT_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
# Camera motion as PROVENANCE.md describes each clip.
EXPECTED = {
    "runner_pan.mp4": "moving (pan)",
    "walker_follow.mp4": "moving (follow)",
    "dribble_handheld.mp4": "moving (handheld)",
    "walker_crowd_handheld.avi": "moving (handheld follow)",
    "lady_running_handheld.mp4": "moving (handheld, strong)",
    "taiji_static.mp4": "static (slight reframing)",
    "juggle_static.mp4": "static (tripod)",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sheets", type=Path, default=None, help="write a contact sheet per clip here")
    parser.add_argument("--json", type=Path, default=None, help="write the raw numbers here")
    parser.add_argument("--end", type=float, default=None, help="only the first S seconds of each clip")
    args = parser.parse_args()
    rows, raw = [], {}
    for name, expected in EXPECTED.items():
        start = time.perf_counter()
        result = track_video_detailed(DATA / "videos" / name, TrackConfig(decode=DecodeConfig(end_s=args.end)))
        wall = time.perf_counter() - start
        s = result.summary()
        s["wall_s"] = wall
        raw[name] = s
        if args.sheets is not None:
            args.sheets.mkdir(parents=True, exist_ok=True)
            write_contact_sheet(args.sheets / f"{Path(name).stem}.png", result.previews)
        n = s["frames"]
        fps = {k: n / v if v > 0 else float("inf") for k, v in s["timings_s"].items()}
        found = s["camera_motion"]
        agrees = "yes" if expected.startswith(found.replace("near-", "")) else "no"
        w, h = s["image_size"]
        rows.append(f"| {name} | {w}x{h} | {n} | {s['person_share']:.2f} | {s['mean_keypoint_conf']:.2f} | "
                    f"{expected} | {found} | {agrees} | {s['camera_max_rotation_deg']:.2f} | "
                    f"{s['camera_translating_share']:.2f} | {s['median_flow_px']:.2f} | {s['up_source']} | "
                    f"{fps['decode']:.0f} | {fps['pose']:.1f} | {fps['odometry']:.1f} | {n / wall:.1f} |")
    print("| clip | size | frames | person share | mean kp conf | camera (PROVENANCE) | camera (found) | agrees | "
          "max rot. deg | translating share | median flow px/frame | up from | decode fps | pose fps | "
          "odometry fps | total fps |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(raw, indent=2))


if __name__ == "__main__":
    main()
