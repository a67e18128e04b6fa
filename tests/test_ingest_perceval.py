"""Frames from outside the twin: ``nser.ingest`` (video / image folder → run folder) and
``nser.perceval`` (perception against YOLO-seg, COCO and plain-box ground truth).

The "outside" frames are twin frames re-encoded, scaled and cropped with OpenCV, so their ground
truth is known exactly: the twin's masks go through the same scale and crop.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from conftest import load_conf

from nser.core.errors import ConfigError
from nser.data.ground_truth import decode_rle, mask_box, read_truth
from nser.data.ingest import FrameFit, import_source
from nser.geometry.obb import PART_FRONT
from nser.perception.evaluation import Prediction, corner_error, evaluate
from nser.perceval import run_evaluation

W, H = 320, 180  # the project's resolution in these tests
SCALE, CROP_X = 1.5, 40  # outside frames: the twin frame ×1.5 (480×270), 40 px cut off each side
SRC_W, SRC_H = int(W * SCALE) - 2 * CROP_X, int(H * SCALE)  # 400 × 270
POSES = [
    (-1.12, 0.0, 0.0),
    (-1.3, 0.3, -0.2),
    (-1.0, -0.4, 0.35),
    (-1.6, 0.1, 0.05),
    (-1.2, -0.2, -0.1),
    (-0.9, 0.2, 0.2),
]


def outside(img: np.ndarray, nearest: bool = False) -> np.ndarray:
    """A twin frame as another camera saw it: scaled ×1.5 and cropped to 400×270."""
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    big = cv2.resize(img, (int(W * SCALE), SRC_H), interpolation=interp)
    return big[:, CROP_X : CROP_X + SRC_W]


@pytest.fixture(scope="module")
def twin_frames():
    from nser.sim.twin import Twin

    cam = dict(load_conf("camera", "anafi"), width=W, height=H)
    twin = Twin(load_conf("sim", "twin"), cam, quality="low")
    twin.set_gimbal(45)
    frames = [twin.render(x, y, 1.1, yaw) for x, y, yaw in POSES]
    intr = twin.intr
    twin.close()
    assert all(f.mask.sum() > 200 for f in frames)
    return [(f.rgb, f.part) for f in frames], intr


def _polygon(mask: np.ndarray) -> np.ndarray:
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return max(cs, key=cv2.contourArea).reshape(-1, 2) + 0.5  # continuous coordinates


@pytest.fixture(scope="module")
def outside_data(twin_frames, tmp_path_factory):
    """An image folder, an mp4, the true masks/parts at the source size and three label sets."""
    root = tmp_path_factory.mktemp("outside")
    frames, _ = twin_frames
    folder = root / "phone"
    folder.mkdir()
    masks, parts = {}, {}
    for k, (rgb, part) in enumerate(frames):
        name = f"IMG_{k + 1}"  # natural order: IMG_2 before IMG_10
        cv2.imwrite(
            str(folder / f"{name}.jpg"),
            cv2.cvtColor(outside(rgb), cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, 92],
        )
        parts[name] = outside(part, nearest=True)
        masks[name] = parts[name] > 0
    video = root / "clip.mp4"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 15.0, (SRC_W, SRC_H))
    assert vw.isOpened()
    for rgb, _ in frames:
        vw.write(cv2.cvtColor(outside(rgb), cv2.COLOR_RGB2BGR))
    vw.release()
    # YOLO-seg polygons (normalised), COCO (polygons, one box-only frame, one RLE), plain boxes
    yolo = root / "yolo_labels"
    yolo.mkdir()
    coco = {"images": [], "annotations": [], "categories": [{"id": 3, "name": "car"}]}
    rows = []
    for j, (name, m) in enumerate(sorted(masks.items())):
        poly = _polygon(m)
        xy = (poly / [SRC_W, SRC_H]).reshape(-1)
        (yolo / f"{name}.txt").write_text("0 " + " ".join(f"{v:.6f}" for v in xy) + "\n")
        b = mask_box(m)
        coco["images"].append(
            {"id": j, "file_name": f"{name}.jpg", "width": SRC_W, "height": SRC_H}
        )
        ann = {
            "id": j,
            "image_id": j,
            "category_id": 3,
            "iscrowd": 0,
            "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]],
        }
        if j == 1:
            ann["segmentation"] = {"size": [SRC_H, SRC_W], "counts": rle_counts(m)}
        elif j != 2:  # frame 2: a box only
            ann["segmentation"] = [poly.reshape(-1).tolist()]
        coco["annotations"].append(ann)
        rows.append({"image": f"{name}.jpg", "x1": b[0], "y1": b[1], "x2": b[2], "y2": b[3]})
    (root / "coco.json").write_text(json.dumps(coco))
    pd.DataFrame(rows).to_csv(root / "boxes.csv", index=False)
    return {"root": root, "folder": folder, "video": video, "masks": masks, "parts": parts}


def rle_counts(mask: np.ndarray) -> list[int]:
    """COCO's uncompressed RLE of a mask (column-major runs, starting with zeros)."""
    flat = mask.T.reshape(-1).astype(np.int8)
    change = np.flatnonzero(np.diff(np.concatenate([[0], flat, [1 - flat[-1]]])))
    return np.diff(np.concatenate([[0], change])).tolist()


def rle_string(counts: list[int]) -> str:
    """pycocotools' compressed RLE string of run lengths (to test the decoder against)."""
    out = []
    for i, x in enumerate(counts):
        x = x - counts[i - 2] if i > 2 else x
        more = True
        while more:
            c = x & 0x1F
            x >>= 5
            more = (x != -1) if (c & 0x10) else (x != 0)
            out.append(chr((c | (0x20 if more else 0)) + 48))
    return "".join(out)


def ingest_cfg(source, **kw) -> dict:
    cfg = load_conf_ingest()
    cfg.update(source=str(source), **kw)
    return cfg


def load_conf_ingest() -> dict:
    from omegaconf import OmegaConf

    raw = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "ingest.yaml")
    cam = load_conf("camera", "anafi")
    raw.camera = cam
    return OmegaConf.to_container(raw, resolve=True)["ingest"]


# ---- geometry of the fit ---------------------------------------------------------------------


def test_frame_fit_crop_and_letterbox_map_points_and_intrinsics():
    crop = FrameFit.make(400, 270, 320, 180, "crop")  # s = 0.8: 320 × 216, 18 px cut top/bottom
    assert (crop.resized_w, crop.resized_h, crop.ox, crop.oy) == (320, 216, 0, -18)
    np.testing.assert_allclose(crop.points([[200, 135]]), [[160, 90]])
    k = crop.intrinsics(349.2, 200, 135)
    assert (
        (k.width, k.height) == (320, 180)
        and k.f == pytest.approx(279.36)
        and (k.cx, k.cy) == (160, 90)
    )
    box = FrameFit.make(400, 270, 320, 180, "letterbox")  # s = 2/3: 267 × 180, 26 px grey each side
    assert (box.resized_w, box.resized_h, box.ox, box.oy) == (267, 180, 26, 0)
    img = box.apply(np.full((270, 400, 3), 200, np.uint8))
    assert (
        img.shape == (180, 320, 3) and (img[:, :20] == 114).all() and (img[:, 40:280] == 200).all()
    )
    with pytest.raises(ConfigError, match="ingest.fit='stretch'"):
        FrameFit.make(400, 270, 320, 180, "stretch")


# ---- ingest ----------------------------------------------------------------------------------


def _meta(run: Path) -> dict:
    return json.loads((run / "meta.json").read_text())


@pytest.mark.slow
def test_image_folder_becomes_a_run_with_scaled_calibration(outside_data, twin_frames, tmp_path):
    _, twin_intr = twin_frames
    # the outside camera: the twin's focal length ×1.5, principal point shifted by the crop;
    # stated at twice the frames' size, so the importer has to scale it
    calib = tmp_path / "cam.txt"
    f2 = twin_intr.f * SCALE * 2
    calib.write_text(
        f"# size: {2 * SRC_W} {2 * SRC_H}\n{f2} 0 {2 * SRC_W / 2}\n0 {f2} {SRC_H}\n0 0 1\n"
    )
    cfg = ingest_cfg(
        outside_data["folder"],
        calibration=str(calib),
        labels=str(outside_data["root"] / "yolo_labels"),
        stride=1,
    )
    res = import_source(cfg, W, H, tmp_path / "runs")
    run = Path(res["run"])
    meta = _meta(run)
    assert res["frames"] == len(POSES) and meta["complete"] and meta["kind"] == "imported"
    assert meta["source"]["kind"] == "images" and meta["source"]["original_size"] == [SRC_W, SRC_H]
    assert len(meta["source"]["sha256"]) == 64 and meta["intrinsics_from"] == "calibration"
    it = meta["intrinsics"]
    assert (it["width"], it["height"]) == (W, H)
    # crop scale 0.8 of a focal length 1.5 × the twin's → 1.2 × the twin's; centre in the middle
    assert it["f"] == pytest.approx(twin_intr.f * 1.2, rel=1e-6) and (it["cx"], it["cy"]) == (
        160.0,
        90.0,
    )
    table = pd.read_csv(run / "frames.csv")
    assert table["source_name"].tolist() == [f"IMG_{k + 1}.jpg" for k in range(len(POSES))]
    # the labels went through the same map: masks match the true masks fitted like the frames
    fit = FrameFit.make(SRC_W, SRC_H, W, H, "crop")
    for k in range(len(POSES)):
        m = cv2.imread(str(run / "masks" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED) > 0
        truth = fit.apply(outside_data["masks"][f"IMG_{k + 1}"].astype(np.uint8), nearest=True) > 0
        assert (m & truth).sum() / (m | truth).sum() > 0.85
        assert (run / "labels" / f"{k:06d}.txt").read_text().startswith("0 ")
    # a re-run keeps the complete run; another configuration is a clear error
    assert import_source(cfg, W, H, tmp_path / "runs")["skipped"]
    from nser.core.errors import DataError

    with pytest.raises(DataError, match="another configuration"):
        import_source(dict(cfg, stride=2), W, H, tmp_path / "runs")


def test_video_becomes_a_run_with_stride_and_assumed_field_of_view(outside_data, tmp_path):
    cfg = ingest_cfg(outside_data["video"], stride=2, fit="letterbox", name="my clip")
    res = import_source(cfg, W, H, tmp_path / "runs")
    run = Path(res["run"])
    assert run.name == "my_clip" and res["frames"] == 3
    meta = _meta(run)
    src = meta["source"]
    assert (
        src["kind"] == "video"
        and src["fps"] == pytest.approx(15.0)
        and src["original_size"] == [SRC_W, SRC_H]
    )
    table = pd.read_csv(run / "frames.csv")
    assert table["source_index"].tolist() == [0, 2, 4]
    np.testing.assert_allclose(table["t"], [0, 2 / 15, 4 / 15], atol=1e-3)
    f_src = (SRC_W / 2) / np.tan(np.radians(69.0) / 2)
    assert meta["intrinsics"]["f"] == pytest.approx(f_src * 267 / 400)
    assert meta["intrinsics"]["cx"] == pytest.approx(200 * 267 / 400 + 26)
    img = cv2.imread(str(run / "images" / "000000.jpg"))
    assert img.shape == (H, W, 3) and abs(int(img[90, 5].mean()) - 114) < 8  # letterbox pad


def test_distortion_is_removed_on_import(tmp_path):
    """A square seen through a barrel lens (and a slightly taller pixel) comes back square and in
    place, and its distorted outline given as a label lands on it."""
    from nser.geometry.calibration import load_calibration

    calib = tmp_path / "cam.yaml"
    calib.write_text(
        f"K: [[349.2, 0, 200], [0, 351.0, 135], [0, 0, 1]]\ndist: [-0.25, 0.06, 0.001, 0, 0]\n"
        f"width: {SRC_W}\nheight: {SRC_H}\n"
    )
    cal = load_calibration(calib)
    ideal = np.zeros((SRC_H, SRC_W), np.uint8)
    ideal[40:110, 50:130] = 255  # off-centre, where the lens bends most
    u, v = np.meshgrid(np.arange(SRC_W) + 0.5, np.arange(SRC_H) + 0.5)
    at = cal.undistort(np.stack([u.ravel(), v.ravel()], 1)) - 0.5  # each real pixel's ideal point
    real = cv2.remap(
        ideal,
        at[:, 0].reshape(u.shape).astype(np.float32),
        at[:, 1].reshape(u.shape).astype(np.float32),
        cv2.INTER_LINEAR,
    )
    folder = tmp_path / "lens"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), cv2.merge([real] * 3))
    cs, _ = cv2.findContours(
        (real > 127).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
    )
    poly = (cs[0].reshape(-1, 2) + 0.5) / [SRC_W, SRC_H]
    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "a.txt").write_text(
        "0 " + " ".join(f"{x:.6f}" for x in poly.ravel()) + "\n"
    )
    cfg = ingest_cfg(
        folder, calibration=str(calib), labels=str(tmp_path / "lab"), image_format="png"
    )
    run = Path(import_source(cfg, W, H, tmp_path / "r")["run"])
    meta = _meta(run)
    assert meta["undistorted"] and meta["intrinsics"]["f"] == pytest.approx(349.2 * 0.8)  # fx kept
    want = FrameFit.make(SRC_W, SRC_H, W, H, "crop").apply(ideal, nearest=True) > 127
    got = cv2.imread(str(run / "images" / "000000.png"), cv2.IMREAD_GRAYSCALE) > 127
    lab = cv2.imread(str(run / "masks" / "000000.png"), cv2.IMREAD_UNCHANGED) > 0
    for m in (got, lab):
        assert (m & want).sum() / (m | want).sum() > 0.98
    raw = FrameFit.make(SRC_W, SRC_H, W, H, "crop").apply(real, nearest=True) > 127
    assert (raw & want).sum() / (raw | want).sum() < 0.9  # the lens did move it


def test_bad_sources_are_clear_errors(outside_data, tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00\x01 this is not a video" * 100)
    with pytest.raises(ConfigError, match="broken.mp4.*cannot be read as a video"):
        import_source(ingest_cfg(bad), W, H, tmp_path / "runs")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no frames here")
    with pytest.raises(ConfigError, match="empty folder"):
        import_source(ingest_cfg(empty), W, H, tmp_path / "runs")
    with pytest.raises(ConfigError, match="does not exist"):
        import_source(ingest_cfg(tmp_path / "nowhere.mp4"), W, H, tmp_path / "runs")
    with pytest.raises(ConfigError, match="ingest.stride=0"):
        import_source(ingest_cfg(outside_data["folder"], stride=0), W, H, tmp_path / "runs")
    with pytest.raises(ConfigError, match="goes with a folder of images"):
        import_source(
            ingest_cfg(outside_data["video"], labels=str(outside_data["root"] / "coco.json")),
            W,
            H,
            tmp_path / "runs",
        )
    other = tmp_path / "wide.txt"  # a calibration of another aspect ratio
    other.write_text("# size: 640 360\n465 0 320\n0 465 180\n0 0 1\n")
    with pytest.raises(ConfigError, match="another aspect ratio"):
        import_source(
            ingest_cfg(outside_data["folder"], calibration=str(other)), W, H, tmp_path / "runs"
        )
    assert not any((tmp_path / "runs").glob("*"))  # nothing half-written


def test_ingest_job_reports_a_bad_video_in_one_paragraph(tmp_path):
    from conftest import run_job

    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"not a video")
    res = run_job("ingest", f"ingest.source={bad}", f"hydra.run.dir={tmp_path / 'o'}")
    assert res.returncode == 2 and "cannot be read as a video" in res.stderr
    assert "Traceback" not in res.stderr


# ---- label formats ---------------------------------------------------------------------------


def test_each_label_format_gives_the_true_boxes_and_masks(outside_data):
    folder, masks = outside_data["folder"], outside_data["masks"]
    root = outside_data["root"]
    for labels, with_masks in (
        (root / "yolo_labels", True),
        (root / "coco.json", True),
        (root / "boxes.csv", False),
    ):
        truths = read_truth(folder, labels)
        assert [t.name for t in truths] == sorted(masks)
        for t in truths:
            true = masks[t.name]
            np.testing.assert_allclose(t.box, mask_box(true), atol=1.01)
            m = t.mask(true.shape)
            if labels.suffix == ".json" and t.name == sorted(masks)[2]:
                assert m is None  # the box-only COCO annotation
            elif with_masks:
                assert (m & true).sum() / (m | true).sum() > 0.9
            else:
                assert m is None and not t.has_mask
    # a folder of plain-box txt files, with a negative frame
    boxes = root / "box_txt"
    boxes.mkdir(exist_ok=True)
    for name, m in masks.items():
        (boxes / f"{name}.txt").write_text(" ".join(f"{v:.1f}" for v in mask_box(m)) + "\n")
    (boxes / "IMG_1.txt").write_text("")
    truths = {t.name: t for t in read_truth(folder, boxes)}
    assert not truths["IMG_1"].has_car and truths["IMG_2"].has_car
    # COCO's compressed RLE string decodes to the same mask
    m = masks["IMG_3"]
    counts = rle_counts(m)
    assert np.array_equal(decode_rle({"size": list(m.shape), "counts": counts}), m)
    assert np.array_equal(decode_rle({"size": list(m.shape), "counts": rle_string(counts)}), m)


def test_bad_labels_are_clear_errors(outside_data, tmp_path):
    folder = outside_data["folder"]
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "IMG_1.txt").write_text("0 0.1 0.1 0.2 0.1 0.2 0.2\n")
    (stray / "IMG_99.txt").write_text("0 0.1 0.1 0.2 0.1 0.2 0.2\n")
    with pytest.raises(ConfigError, match="IMG_99.txt points at the frame 'IMG_99'"):
        read_truth(folder, stray)
    coco = json.loads((outside_data["root"] / "coco.json").read_text())
    coco["images"][0]["file_name"] = "missing.jpg"
    (tmp_path / "c.json").write_text(json.dumps(coco))
    with pytest.raises(ConfigError, match="missing.jpg"):
        read_truth(folder, tmp_path / "c.json")
    (tmp_path / "labels.xml").write_text("<annotation/>")
    with pytest.raises(ConfigError, match="unknown label format"):
        read_truth(folder, tmp_path / "labels.xml")
    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / "IMG_1.txt").write_text("1 2 3\n")
    with pytest.raises(ConfigError, match="no label format"):
        read_truth(folder, odd)
    with pytest.raises(ConfigError, match="does not fit"):
        read_truth(folder, outside_data["root"] / "coco.json", fmt="yolo")
    (tmp_path / "other.json").write_text('{"frames": []}')
    with pytest.raises(ConfigError, match="not COCO"):
        read_truth(folder, tmp_path / "other.json")
    with pytest.raises(ConfigError, match="no ground truth of its own"):
        read_truth(folder)


# ---- the evaluation --------------------------------------------------------------------------


class FakeSegmenter:
    """Knows the true masks and parts (by frame content) and degrades them: the first frame is
    missed, the others are shifted 2 px to the right, front/back included."""

    def __init__(self, truth: dict[bytes, tuple[np.ndarray, np.ndarray | None]]) -> None:
        self.truth = truth

    def __call__(self, rgb: np.ndarray) -> Prediction | None:
        k = self.key(rgb)
        if k == sorted(self.truth)[0]:
            return None  # one missed car
        m, part = self.truth[k]
        return Prediction(
            np.roll(m, 2, axis=1), 0.9, None if part is None else np.roll(part, 2, axis=1)
        )

    @staticmethod
    def key(rgb: np.ndarray) -> bytes:
        return cv2.resize(rgb, (8, 8), interpolation=cv2.INTER_AREA).tobytes()


def test_evaluation_measures_a_known_degradation(outside_data, tmp_path):
    from nser.geometry.obb import mask_centroid
    from nser.geometry.split import split_by_front_point
    from nser.perception.evaluation import read_rgb

    folder, masks, parts = outside_data["folder"], outside_data["masks"], outside_data["parts"]
    # front points: the centroid of the twin's front part, as annotate's points file
    points = tmp_path / "front.csv"
    rows = [
        {"image": f"{n}.jpg", "x": c[0] + 0.5, "y": c[1] + 0.5}
        for n, p in parts.items()
        if (c := mask_centroid(p == PART_FRONT)) is not None
    ]
    pd.DataFrame(rows).to_csv(points, index=False)
    truths = read_truth(folder, outside_data["root"] / "yolo_labels", front_points=points)
    table = {}
    for t in truths:
        m = t.mask(masks[t.name].shape)
        front = (t.front[0] - 0.5, t.front[1] - 0.5)
        table[FakeSegmenter.key(read_rgb(t.image))] = (m, split_by_front_point(m, front))
    ev = evaluate(truths, FakeSegmenter(table), worst=4)
    s = ev.summary
    n = len(truths)
    assert s["car_frames"] == n and s["detection_rate"] == pytest.approx((n - 1) / n)
    # a 2 px shift: the IoU of each detected frame is that of the mask with itself shifted
    detected = [r for r in ev.rows if r["detected"]]
    assert len(detected) == n - 1
    for r in detected:
        m = table[FakeSegmenter.key(read_rgb(Path(r["image"])))][0]
        want = (m & np.roll(m, 2, axis=1)).sum() / (m | np.roll(m, 2, axis=1)).sum()
        assert r["mask_iou"] == pytest.approx(want)
    assert s["mask_iou"] == pytest.approx(sum(r["mask_iou"] for r in detected) / n)
    assert 0.5 < s["box_iou_detected"] < 1.0 and s["corner_error_px"] == pytest.approx(2.0, abs=0.3)
    # keypoints: true parts from the front points, predicted parts shifted: ≈ 2 px, in order
    assert s["keypoint_frames"] == n and s["keypoint_error_px"] == pytest.approx(2.0, abs=0.3)
    thr = 10 * SRC_W / 640  # 10 px at 640 px width
    assert s["keypoint_within_rate"] == pytest.approx((n - 1) / n) and thr > 2.3
    assert ev.worst[0].row["detected"] is False  # the miss is the worst frame
    from nser.perception.evaluation import worst_sheet

    sheet = worst_sheet(ev.worst, {str(t.image): t for t in truths}, title="test")
    assert sheet.shape[1] > 2 * 200 and cv2.imwrite(str(tmp_path / "sheet.png"), sheet)
    assert (
        corner_error(
            np.array([[0, 0], [4, 0], [4, 2], [0, 2]]), np.array([[4, 2], [0, 2], [0, 0], [4, 0]])
        )
        == 0
    )


def test_coco_import_keeps_outlines_and_box_only_frames(outside_data, tmp_path):
    cfg = ingest_cfg(outside_data["folder"], labels=str(outside_data["root"] / "coco.json"))
    run = Path(import_source(cfg, W, H, tmp_path / "runs")["run"])
    assert len(list((run / "masks").glob("*.png"))) == len(POSES) - 1
    boxes = pd.read_csv(run / "boxes.csv")
    assert boxes["image"].tolist() == ["000002.jpg"]  # the box-only COCO frame
    assert "car_pixels" not in pd.read_csv(run / "frames.csv").columns  # not known everywhere
    truths = read_truth(run)
    assert len(truths) == len(POSES) and sum(t.has_mask for t in truths) == len(POSES) - 1
    fit = FrameFit.make(SRC_W, SRC_H, W, H, "crop")
    true = fit.apply(outside_data["masks"]["IMG_3"].astype(np.uint8), nearest=True) > 0
    np.testing.assert_allclose(truths[2].box, mask_box(true), atol=1.5)
    assert truths[1].has_mask  # the RLE frame: its mask warped like the frame


def test_segmenter_and_splitter_give_ordered_keypoints(outside_data):
    """The learned teacher's path (segmenter → splitter → keypoints), with an untrained splitter:
    its keypoints exist and are scored against the true parts (the truth's own front points)."""
    from nser.models.splitter import SplitterModule
    from nser.perception.evaluation import SegmenterPredictor, read_rgb
    from nser.perception.splitter import SplitterPredictor
    from nser.perception.yolo import Segmentation

    masks = outside_data["masks"]
    truths = read_truth(outside_data["folder"], outside_data["root"] / "yolo_labels")[:3]
    for t in truths:
        m = t.mask(masks[t.name].shape)
        ys, xs = np.nonzero(m)
        t.front = (float(xs.mean()) + 0.5, float(ys.min()) + 0.5)  # the top of the car
    by_key = {FakeSegmenter.key(read_rgb(t.image)): t for t in truths}

    def segment(rgb):
        m = by_key[FakeSegmenter.key(rgb)].mask(rgb.shape[:2])
        return Segmentation(m, 0.9, np.zeros((0, 2)))

    splitter = SplitterPredictor.from_module(SplitterModule(input_mode="roi", roi_size=32))
    s = evaluate(truths, SegmenterPredictor(segment, splitter), worst=0).summary
    assert s["detection_rate"] == 1.0 and s["mask_iou"] == pytest.approx(1.0)
    assert s["corner_error_px"] == pytest.approx(0.0)  # the same mask: the same box
    assert s["keypoint_frames"] == 3 and s["keypoint_error_px"] is not None
    # the box is right, so an error can only be a wrong front: 0 or a swap of the box's sides
    assert (
        0.0 <= s["keypoint_error_px"] < max(masks[t.name].shape)
        and s["keypoint_within_rate"] is not None
    )


@pytest.mark.slow
def test_imported_run_goes_through_annotate_label_and_perceval(outside_data, tmp_path):
    """An imported phone folder with labels: annotate splits its masks, label flies the teacher
    on the parts, perceval scores a fake segmenter + splitter with keypoints."""
    from omegaconf import OmegaConf

    import nser.annotate as annotate
    import nser.label as label

    cfg = ingest_cfg(outside_data["folder"], labels=str(outside_data["root"] / "yolo_labels"))
    run = Path(import_source(cfg, W, H, tmp_path / "data" / "runs")["run"])
    assert (run / "masks").is_dir() and len(list((run / "masks").glob("*.png"))) == len(POSES)
    assert _meta(run)["masks_from"] == "labels"
    # annotate: the car faces +x, away from the camera: its front is up the frame
    a = OmegaConf.create(
        {
            "annotate": {
                "source": str(run),
                "front_point": [160, 0],
                "points_file": None,
                "overwrite": False,
                "host": "127.0.0.1",
                "port": 0,
            }
        }
    )
    res = annotate.run(a, tmp_path / "ann")
    assert res["written"] == len(POSES)
    part = cv2.imread(str(run / "parts" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert (part == PART_FRONT).sum() > 0
    from nser.data.splitter_data import index_frames

    assert len(index_frames([run])) == len(POSES)  # the splitter trains on it like a twin run
    # label: the teacher on the annotated parts (oracle perception reads parts/)
    with _compose(
        "label",
        [
            f"label.source={tmp_path / 'data'}",
            f"camera.width={W}",
            f"camera.height={H}",
            "label.progress=false",
        ],
    ) as c:
        res = label.run(c, tmp_path / "lab")
    assert res["runs"] == 1 and res["labelled"] >= len(POSES) - 2
    # perceval on the run's own truth (masks + parts now): keypoints are measured too
    truths = read_truth(run)
    assert sum(t.has_car for t in truths) == len(POSES)

    class Perfect:
        def __call__(self, rgb):
            t = by_key[FakeSegmenter.key(rgb)]
            m = t.mask(rgb.shape[:2])
            return None if m is None or not m.any() else Prediction(m, 0.95, t.part(rgb.shape[:2]))

    from nser.perception.evaluation import read_rgb

    by_key = {FakeSegmenter.key(read_rgb(t.image)): t for t in truths}
    c = {
        "perceval": dict(load_conf_perceval(), source=str(run), progress=False),
        "perception": {"name": "learned"},
    }
    s = run_evaluation(c, tmp_path / "pe", predictor=Perfect())
    assert s["detection_rate"] == 1.0 and s["mask_iou"] == pytest.approx(1.0)
    assert s["keypoint_frames"] >= len(POSES) - 2 and s["keypoint_error_px"] == pytest.approx(0.0)
    assert s["keypoint_within_rate"] == 1.0
    assert len(s["per_frame"]) == len(POSES) and s["per_frame"][0]["mask_iou"] == pytest.approx(1.0)
    assert (tmp_path / "pe" / "per_frame.csv").is_file() and (
        tmp_path / "pe" / "worst_frames.png"
    ).is_file()


def load_conf_perceval() -> dict:
    from omegaconf import OmegaConf

    raw = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "perceval.yaml")
    return OmegaConf.to_container(raw.perceval, resolve=True)


class _compose:
    def __init__(self, job: str, overrides: list[str]) -> None:
        self.job, self.overrides = job, overrides

    def __enter__(self):
        from hydra import compose, initialize_config_dir

        self.ctx = initialize_config_dir(
            config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"
        )
        self.ctx.__enter__()
        return compose(config_name=self.job, overrides=self.overrides)

    def __exit__(self, *exc):
        self.ctx.__exit__(*exc)


@pytest.fixture(scope="module")
def untrained_weights(tmp_path_factory):
    """A real YOLO11n-seg file, untrained (so it finds nothing at the confidence gate)."""
    from nser._offline import ensure_offline

    ensure_offline()
    from ultralytics import YOLO

    weights = tmp_path_factory.mktemp("yolo") / "untrained.pt"
    YOLO("yolo11n-seg.yaml", task="segment").save(str(weights))
    return weights


@pytest.mark.slow
def test_yolo_masks_on_import_are_not_ground_truth(outside_data, untrained_weights, tmp_path):
    cfg = ingest_cfg(
        outside_data["folder"], yolo_weights=str(untrained_weights), yolo_imgsz=64, max_frames=2
    )
    from nser.perception.yolo import YoloSegmenter

    def make_segmenter():
        return YoloSegmenter(str(untrained_weights), imgsz=64)

    run = Path(import_source(cfg, W, H, tmp_path / "runs", make_segmenter)["run"])
    assert _meta(run)["masks_from"] == "yolo" and len(list((run / "masks").glob("*.png"))) == 2
    with pytest.raises(ConfigError, match="predicted by a YOLO model"):
        read_truth(run)
    with pytest.raises(ConfigError, match="choose one"):
        import_source(
            dict(cfg, labels=str(outside_data["root"] / "coco.json")), W, H, tmp_path / "r2"
        )


@pytest.mark.slow
def test_perceval_job_scores_an_untrained_yolo_and_refuses_the_oracle(
    outside_data, untrained_weights, tmp_path
):
    """The whole job with a real (untrained, so blind) YOLO on a COCO-labelled folder."""
    from nser.perceval import build_predictor

    with pytest.raises(ConfigError, match="not applicable"):
        build_predictor({"name": "oracle"})
    weights = untrained_weights
    with _compose(
        "perceval",
        [
            f"perceval.source={outside_data['folder']}",
            f"perceval.labels={outside_data['root'] / 'coco.json'}",
            f"perception.yolo_weights={weights}",
            "perception.imgsz=64",
            "perceval.progress=false",
        ],
    ) as c:
        from nser.perceval import run

        s = run(c, tmp_path / "pe")
    assert s["frames"] == len(POSES) and s["car_frames"] == len(POSES)
    assert s["detection_rate"] == 0.0 and s["box_iou"] == 0.0 and s["mask_iou"] == 0.0
    assert s["mask_frames"] == len(POSES) - 1  # one COCO frame has a box only
    sheet = cv2.imread(s["worst_frames_png"])
    assert sheet is not None and sheet.shape[0] > 200


def test_perceval_builds_the_configured_runtime_for_each_frame_size(tmp_path, monkeypatch):
    """perception.runtime / precision / window reach the segmenter and the splitter (they were
    once ignored: an OpenVINO run scored torch), built once for each frame size met."""
    import nser.perception.learned as learned
    import nser.perception.splitter as splitter_mod
    from nser.perceval import build_predictor

    built, runtimes = [], []

    def fake_segmenter(weights, cfg, intr):
        built.append((cfg["runtime"], cfg.get("precision"), intr.height, intr.width))
        return lambda rgb: None  # finds nothing

    class FakeSplitter:
        def __init__(self, path, device="cpu", mode=None):
            pass

        def set_runtime(self, runtime, precision, hw):
            runtimes.append((runtime, precision, hw))
            return self

    monkeypatch.setattr(learned, "build_segmenter", fake_segmenter)
    monkeypatch.setattr(splitter_mod, "SplitterPredictor", FakeSplitter)
    files = {k: tmp_path / f"{k}.bin" for k in ("yolo", "split")}
    for f in files.values():
        f.write_bytes(b"x")
    predictor = build_predictor(
        {
            "name": "learned",
            "yolo_weights": str(files["yolo"]),
            "splitter_checkpoint": str(files["split"]),
            "runtime": "openvino",
            "precision": "bf16",
        }
    )
    for hw in ((36, 64), (36, 64), (90, 160)):
        assert predictor(np.zeros((*hw, 3), np.uint8)) is None
    assert built == [("openvino", "bf16", 36, 64), ("openvino", "bf16", 90, 160)]
    assert runtimes == [("openvino", "bf16", (36, 64)), ("openvino", "bf16", (90, 160))]
    built.clear()
    torch_predictor = build_predictor(
        {"name": "learned", "yolo_weights": str(files["yolo"]), "runtime": "torch"}
    )
    for hw in ((36, 64), (90, 160)):
        assert torch_predictor(np.zeros((*hw, 3), np.uint8)) is None
    assert len(built) == 1  # torch takes any size: one perception for all frames
