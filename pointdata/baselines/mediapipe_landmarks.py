"""MediaPipe pose + hand landmarks of a list of images (run by .venv-baselines/bin/python, not .venv).

This file is a standalone script: it imports only the standard library, numpy, OpenCV and MediaPipe
0.10.21 (the environment ``./run.sh baselines`` creates), never the pointdata package, whose
dependencies (numpy 2, protobuf 5) clash with MediaPipe's. ``pointdata baseline skeleton`` runs it
and turns the landmarks into pointing directions (pointdata/baselines/skeleton.py).

    .venv-baselines/bin/python pointdata/baselines/mediapipe_landmarks.py REQUEST.json OUT.json

REQUEST.json: ``{"images": [{"id": "...", "path": "..."}, ...]}``. OUT.json: ``{"mediapipe": version,
"models": {...}, "results": [...]}``, one result per image, in order::

    {"id", "width", "height", "error": null | "why the image could not be read",
     "pose": null | {"landmarks": [[x, y, z, visibility] x 33],   # x, y in [0, 1] of width / height
                     "world": [[x, y, z] x 33]},                  # metres, origin between the hips
     "hands": [{"score", "label", "landmarks": [[x, y, z] x 21], "world": [[x, y, z] x 21]}, ...]}

Models: the legacy ``mp.solutions`` graphs in static-image mode with model_complexity=1, i.e. the
pose_landmark_full.tflite and hand_landmark_full.tflite files inside the wheel (complexity 0 and 2
would download models, which this never does).
"""

from __future__ import annotations

import json
import sys


def _pose(res) -> dict | None:
    if res.pose_landmarks is None:
        return None
    lm = [[p.x, p.y, p.z, p.visibility] for p in res.pose_landmarks.landmark]
    world = [[p.x, p.y, p.z] for p in res.pose_world_landmarks.landmark] if res.pose_world_landmarks else None
    return {"landmarks": lm, "world": world}


def _hands(res) -> list[dict]:
    out = []
    for k, lms in enumerate(res.multi_hand_landmarks or []):
        cls = res.multi_handedness[k].classification[0] if res.multi_handedness else None
        world = res.multi_hand_world_landmarks[k] if res.multi_hand_world_landmarks else None
        out.append({
            "score": float(cls.score) if cls else None,
            "label": cls.label if cls else None,
            "landmarks": [[p.x, p.y, p.z] for p in lms.landmark],
            "world": [[p.x, p.y, p.z] for p in world.landmark] if world else None,
        })
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: mediapipe_landmarks.py REQUEST.json OUT.json", file=sys.stderr)
        return 2
    import cv2
    import mediapipe as mp

    with open(argv[0], encoding="utf-8") as f:
        request = json.load(f)
    images = request["images"]
    min_conf = float(request.get("min_detection_confidence", 0.5))
    results = []
    progress = request.get("progress", False)
    with mp.solutions.pose.Pose(static_image_mode=True, model_complexity=1, min_detection_confidence=min_conf) as pose, \
            mp.solutions.hands.Hands(static_image_mode=True, model_complexity=1, max_num_hands=2,
                                     min_detection_confidence=min_conf) as hands:
        for n, item in enumerate(images):
            bgr = cv2.imread(item["path"], cv2.IMREAD_COLOR)
            if bgr is None:
                results.append({"id": item["id"], "width": 0, "height": 0, "error": "image could not be read",
                                "pose": None, "hands": []})
                continue
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            h, w = rgb.shape[:2]
            results.append({"id": item["id"], "width": w, "height": h, "error": None,
                            "pose": _pose(pose.process(rgb)), "hands": _hands(hands.process(rgb))})
            if progress:
                print(f"progress {n + 1} {len(images)}", file=sys.stderr, flush=True)
    doc = {"mediapipe": mp.__version__, "models": {"pose": "pose_landmark_full.tflite (model_complexity=1)",
                                                   "hands": "hand_landmark_full.tflite (model_complexity=1)"},
           "results": results}
    with open(argv[1], "w", encoding="utf-8") as f:
        json.dump(doc, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
