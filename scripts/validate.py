#!/usr/bin/python3
"""The Python half of scripts/validate (see README.md, "Validation matrix").

Subcommands:
  reencode  an image series' frames re-encoded as 8-bit grey JPEG, its index otherwise identical
  split     an index split into the frames a labelled calibration is fitted on and those scored
  argv      one step's command line from a `sitecast run` folder's run.json, with options replaced
  score     Table 1 of one case's estimates.csv against its truth (and its Lambertian map's
            precision and recall when given)
  lambertian  precision and recall of one Lambertian map alone
  table     the rows of every case as one Markdown table (printed, validate.md) and validate.csv

Only `score` and `lambertian` read truth (true V, Lambertian masks, true range); what they read
is never given to a sitecast command. Needs Debian's python3-numpy, python3-pil and python3-gdal.
"""

import argparse
import csv
import io
import json
import math
import shlex
import sys
from pathlib import Path

RANGES = (400, 1000, 5000, 10000, 15000)
PAPER = (9.0, 10.5, 28.5, 55.8, 55.3)
FIT_MAX_V = 1000.0  # labelled fits use frames up to this V (the paper's calibration range)
LAMBERTIAN_R = 0.8  # a pixel is called Lambertian where r > this
LAMBERTIAN_MAX_RANGE = 15000.0  # ... counted only within this range of the camera (m)


class Failure(Exception):
    pass


# ---------------------------------------------------------------------------------------------
# Series indexes (the format sitecast reads: a header naming the columns, any order, matched
# case-insensitively; blank lines and lines starting with '#' skipped).


class Index:
    def __init__(self, path):
        self.path = Path(path)
        try:
            text = self.path.read_text(encoding="utf-8-sig")
        except OSError as e:
            raise Failure(f"cannot read the index '{path}': {e}") from e
        lines = [l for l in text.splitlines() if l.strip() and not l.lstrip().startswith("#")]
        if not lines:
            raise Failure(f"index '{path}' is empty")
        records = list(csv.reader(lines))
        self.header = records[0]
        self.rows = records[1:]
        self.columns = {name.strip().lower(): i for i, name in enumerate(self.header)}
        if "file" not in self.columns:
            raise Failure(f"index '{path}' has no 'file' column (header: {','.join(self.header)})")

    def field(self, row, name):
        i = self.columns.get(name)
        return row[i].strip() if i is not None and i < len(row) else ""

    def files(self):
        return [self.field(row, "file") for row in self.rows]

    def visibility(self, row):
        text = self.field(row, "visibility_m")
        if not text:
            return None
        try:
            v = float(text)
        except ValueError as e:
            raise Failure(f"index '{self.path}': visibility_m '{text}' is not a number") from e
        if not (math.isfinite(v) and v > 0):
            raise Failure(f"index '{self.path}': visibility_m '{text}' is not a positive number")
        return v

    def clear_sky(self, row):
        return self.field(row, "clear_sky").lower() in ("1", "true", "yes")


def write_csv(path, header, rows):
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    Path(path).write_text(buffer.getvalue(), encoding="utf-8")


# ---------------------------------------------------------------------------------------------


def cmd_reencode(a):
    from PIL import Image

    index = Index(a.index)
    out = Path(a.out)
    images = out / "images"
    images.mkdir(parents=True, exist_ok=True)
    col = index.columns["file"]
    rows = []
    for row in index.rows:
        name = row[col].strip()
        source = Path(a.images) / name
        try:
            with Image.open(source) as img:
                img.load()
                if img.mode != "L":
                    raise Failure(f"{source}: mode {img.mode}, expected 8-bit grey (L)")
                jpeg = Path(name).with_suffix(".jpg")
                (images / jpeg).parent.mkdir(parents=True, exist_ok=True)
                img.save(images / jpeg, "JPEG", quality=a.quality)
        except OSError as e:
            raise Failure(f"cannot re-encode '{source}': {e}") from e
        row = list(row)
        row[col] = str(jpeg)
        rows.append(row)
    write_csv(out / "index.csv", index.header, rows)
    print(f"{len(rows)} frames of {a.index} re-encoded as JPEG q{a.quality} into {images}")


def cmd_split(a):
    """fit.csv: the clear-sky frames (never scored: V > 15 km) and every other fog/haze frame with
    V <= 1000 m, alternating in index order (the 1st, 3rd, 5th … of them); test.csv: every other
    frame, without the visibility_m column (the estimator does not see the truth)."""
    index = Index(a.index)
    if "visibility_m" not in index.columns:
        raise Failure(f"index '{a.index}' has no visibility_m column: nothing to fit on")
    fit, test = [], []
    k = 0
    for row in index.rows:
        v = index.visibility(row)
        if index.clear_sky(row):
            fit.append(row)
        elif v is not None and v <= FIT_MAX_V:
            (fit if k % 2 == 0 else test).append(row)
            k += 1
        else:
            test.append(row)
    drop = index.columns["visibility_m"]
    strip = lambda r: [x for i, x in enumerate(r) if i != drop]
    write_csv(a.fit, index.header, fit)
    write_csv(a.test, strip(index.header), [strip(r) for r in test])
    fog_fit = sum(1 for r in fit if not index.clear_sky(r))
    print(f"{a.index}: fit {fog_fit} fog/haze frames (V <= {FIT_MAX_V:.0f} m) "
          f"+ {len(fit) - fog_fit} clear-sky frames -> {a.fit}; {len(test)} frames -> {a.test}")


def cmd_highway(a):
    """The highway case's inputs from the benchmark's PublishedData/ (Z-H-XU/Benchmark-Visibility):
    index.csv (every frame of VideoFrame/DataYYYYMMDD/, file,time,visibility_m: the day's 64
    meter readings of GroundTruth/Vis-DD-Feb-2020.mat in the sorted order of its frames, local
    time UTC+8 from the file name), fit_index.csv (the first 10 days), test_index.csv (the other
    days, without visibility_m), clear_index.csv (the fit days' frames at the meter's cap,
    20 000 m, for the Lambertian map) and a flat DTM at height 0 around the camera (dtm.tif)."""
    import numpy as np
    import scipy.io
    from osgeo import gdal, osr

    data, out = Path(a.data), Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    days = sorted(d for d in (data / "VideoFrame").iterdir() if d.is_dir() and d.name.startswith("Data"))
    if not days:
        raise Failure(f"'{data}/VideoFrame' has no DataYYYYMMDD folder")
    rows = []
    for n, day in enumerate(days):
        date = day.name[4:]
        frames = sorted(f.name for f in day.iterdir() if f.suffix.lower() == ".jpg")
        mat = data / "GroundTruth" / f"Vis-{date[6:8]}-Feb-{date[:4]}.mat"
        try:
            readings = np.ravel(scipy.io.loadmat(mat)["vis_data"]).astype(float)
        except (OSError, KeyError, ValueError) as e:
            raise Failure(f"cannot read the meter readings '{mat}': {e}") from e
        if len(readings) != len(frames):
            raise Failure(f"'{mat}': {len(readings)} readings for the {len(frames)} frames of '{day}'")
        for name, v in zip(frames, readings):
            y, mo, d, hh, mm = name[:-4].split("-")
            time = f"{y}-{mo}-{d}T{hh}:{mm}:00+08:00"
            rows.append((n, [f"VideoFrame/{day.name}/{name}", time, f"{v:g}"]))
    header = ["file", "time", "visibility_m"]
    fit = [r for n, r in rows if n < a.fit_days]
    test = [r for n, r in rows if n >= a.fit_days]
    write_csv(out / "index.csv", header, [r for _, r in rows])
    write_csv(out / "fit_index.csv", header, fit)
    write_csv(out / "test_index.csv", header[:2], [r[:2] for r in test])
    clear = [r for r in fit if float(r[2]) >= 20000]
    write_csv(out / "clear_index.csv", header, clear)
    # The flat road: 6 km square at 10 m, height 0, in the camera's frame.
    camera = json.loads(Path(a.camera).read_text(encoding="utf-8"))
    x, y, _ = camera["pose"]["position"]
    n, px = 601, 10.0
    ds = gdal.GetDriverByName("GTiff").Create(str(out / "dtm.tif"), n, n, 1, gdal.GDT_Float32)
    ds.SetGeoTransform((x - (n // 2 + 0.5) * px, px, 0, y + (n // 2 + 0.5) * px, 0, -px))
    srs = osr.SpatialReference()
    srs.SetFromUserInput(camera["pose"]["crs"])
    ds.SetProjection(srs.ExportToWkt())
    ds.GetRasterBand(1).WriteArray(np.zeros((n, n), np.float32))
    ds = None
    print(f"{data}: {len(rows)} frames of {len(days)} days; fit {len(fit)} (the first {a.fit_days} days, "
          f"{len(clear)} at 20 000 m), test {len(test)} -> {out}")


def cmd_argv(a):
    """The command `sitecast run` executes for a step (run.json), options replaced or dropped,
    written NUL-separated (without the program name) for bash's mapfile."""
    try:
        run = json.loads(Path(a.run_json).read_text())
        command = next(s["command"] for s in run["steps"] if s["name"] == a.step)
    except (OSError, ValueError, KeyError) as e:
        raise Failure(f"cannot read step '{a.step}' from '{a.run_json}': {e!r}") from e
    except StopIteration as e:
        raise Failure(f"'{a.run_json}' has no step '{a.step}'") from e
    words = shlex.split(command)
    expected = ["sitecast"] + a.expect.split()
    if words[: len(expected)] != expected:
        raise Failure(f"step '{a.step}' of '{a.run_json}' is '{command}', not '{' '.join(expected)} …'")
    words = words[1:]

    def positions(flag):
        return [i for i, w in enumerate(words) if w == flag or w.startswith(flag + "=")]

    for name, value in a.set or []:
        flag = "--" + name
        found = positions(flag)
        if not found:
            raise Failure(f"step '{a.step}' ('{command}') has no {flag} to replace")
        for i in found:
            if words[i] == flag:
                words[i + 1] = value
            else:
                words[i] = f"{flag}={value}"
    for name in a.drop or []:
        flag = "--" + name
        for i in reversed(positions(flag)):
            del words[i : i + (2 if words[i] == flag else 1)]
    Path(a.to).write_bytes(b"".join(w.encode() + b"\0" for w in words))
    print("sitecast " + " ".join(shlex.quote(w) for w in words))


# ---------------------------------------------------------------------------------------------
# Scoring.


def read_raster(path):
    import numpy as np
    from osgeo import gdal

    gdal.UseExceptions()
    try:
        ds = gdal.Open(str(path))
        return np.asarray(ds.GetRasterBand(1).ReadAsArray(), dtype=np.float64)
    except RuntimeError as e:
        raise Failure(f"cannot read raster '{path}': {e}") from e


def read_mask(path):
    import numpy as np
    from PIL import Image

    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("L")) > 127
    except OSError as e:
        raise Failure(f"cannot read mask '{path}': {e}") from e


def lambertian_scores(map_path, mask_path, range_path):
    """Precision and recall of the pixels with r > 0.8 against the true mask, over the pixels
    with a true range of at most 15 km."""
    import numpy as np

    r = read_raster(map_path)
    mask = read_mask(mask_path)
    rng = read_raster(range_path)
    if not (r.shape == mask.shape == rng.shape):
        raise Failure(f"sizes differ: map {map_path} {r.shape[::-1]}, mask {mask_path} "
                      f"{mask.shape[::-1]}, range {range_path} {rng.shape[::-1]}")
    with np.errstate(invalid="ignore"):
        near = np.isfinite(rng) & (rng <= LAMBERTIAN_MAX_RANGE)
        called = near & np.isfinite(r) & (r > LAMBERTIAN_R)
    true = near & mask
    hit = int((called & true).sum())
    return {
        "map": str(map_path),
        "pixels_in_range": int(near.sum()),
        "called": int(called.sum()),
        "true": int(true.sum()),
        "true_positive": hit,
        "precision": hit / int(called.sum()) if called.any() else None,
        "recall": hit / int(true.sum()) if true.any() else None,
    }


def parse_number(text):
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def cmd_score(a):
    truth_index = Index(a.truth)
    if "visibility_m" not in truth_index.columns:
        raise Failure(f"truth '{a.truth}' has no visibility_m column")
    truth = {}
    for row in truth_index.rows:
        v = truth_index.visibility(row)
        if v is not None:
            truth[truth_index.field(row, "file")] = v
    scored = Index(a.scored).files()
    fit_index = Index(a.fit)
    fit = set(fit_index.files())
    # The frames the fit actually used: labelled, those with a true V up to 1000 m; fog-free,
    # the clear-sky ones.
    if a.mode == "labelled":
        fitted = sum(1 for r in fit_index.rows if (fit_index.visibility(r) or math.inf) <= FIT_MAX_V)
    else:
        fitted = sum(1 for r in fit_index.rows if fit_index.clear_sky(r))
    both = sorted(fit & set(scored))
    if both:
        raise Failure(f"{len(both)} frame(s) both fitted ({a.fit}) and scored ({a.scored}), e.g. {both[0]}")
    if len(set(scored)) != len(scored):
        raise Failure(f"'{a.scored}' lists a frame twice")
    no_truth = [f for f in scored if f not in truth]
    if no_truth:
        raise Failure(f"{len(no_truth)} scored frame(s) have no true V in '{a.truth}', e.g. {no_truth[0]}")

    estimates = {}
    try:
        with open(a.estimates, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(l for l in f if l.strip() and not l.lstrip().startswith("#"))
            for key in ("file", "visibility_m", "flag"):
                if key not in (reader.fieldnames or []):
                    raise Failure(f"'{a.estimates}' has no '{key}' column")
            for row in reader:
                if row["file"] in estimates:
                    raise Failure(f"'{a.estimates}' has two rows for '{row['file']}'")
                estimates[row["file"]] = row
    except OSError as e:
        raise Failure(f"cannot read '{a.estimates}': {e}") from e

    frames = []
    for name in scored:
        row = estimates.get(name)
        x = parse_number(row.get("visibility_m")) if row else None
        v = truth[name]
        frames.append({
            "v": v,
            "x": x,
            "flag": (row.get("flag") or "").strip() if row else "missing",
            "error": abs(x - v) / v if x is not None else 1.0,
        })
    cells = []
    for top in RANGES:
        errs = [f["error"] for f in frames if f["v"] <= top]
        cells.append({
            "max_m": top,
            "frames": len(errs),
            "mean_relative_error": sum(errs) / len(errs) if errs else None,
        })
    low = [f for f in frames if f["v"] <= 400]
    fog = [f for f in frames if f["v"] <= 1000]
    result = {
        "case": a.label,
        "mode": a.mode,
        "fit_frames": fitted,
        "scored_frames": len(scored),
        "without_estimate": sum(1 for f in frames if f["flag"] == "missing"),
        "unreadable_value": sum(1 for f in frames if f["x"] is None),
        "table1": cells,
        "below_range_le_400": {"flagged": sum(1 for f in low if f["flag"] == "below_range"), "of": len(low)},
        "le_1000_reported_above_2000": {
            "frames": sum(1 for f in fog if f["x"] is not None and f["x"] > 2000), "of": len(fog)},
        "estimates": a.estimates,
        "truth": a.truth,
    }
    if a.map:
        result["lambertian"] = lambertian_scores(a.map, a.mask, a.range)
    Path(a.json).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("case", "table1")}))


def cmd_lambertian(a):
    result = {"case": a.label, "lambertian": lambertian_scores(a.map, a.mask, a.range)}
    Path(a.json).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))


# ---------------------------------------------------------------------------------------------
# The table.

HEADER = ["case", "fit / scored frames", "0–400", "0–1000", "0–5000", "0–10000", "0–15000",
          "below_range, V ≤ 400 m", "V ≤ 1000 m reported > 2000 m",
          f"Lambertian r > {LAMBERTIAN_R} within {LAMBERTIAN_MAX_RANGE / 1000:.0f} km: precision / recall"]


def pct(x):
    return "—" if x is None else f"{100 * x:.1f} %"


def markdown_row(case):
    lam = case.get("lambertian")
    lam_cell = "—" if lam is None else f"{pct(lam['precision'])} / {pct(lam['recall'])}"
    if "table1" not in case:
        return [case["case"], "—"] + ["—"] * 7 + [lam_cell]
    cells = [f"{pct(c['mean_relative_error'])} ({c['frames']})" for c in case["table1"]]
    b = case["below_range_le_400"]
    h = case["le_1000_reported_above_2000"]
    return ([case["case"], f"{case['fit_frames']} / {case['scored_frames']}"] + cells
            + [f"{b['flagged']} of {b['of']}", f"{h['frames']} of {h['of']}", lam_cell])


def cmd_table(a):
    cases = [json.loads(Path(p).read_text()) for p in a.cases]
    rows = [markdown_row(c) for c in cases]
    rows.append(['paper, "Our method"', "—"] + [f"{p:.1f} %" for p in PAPER] + ["—"] * 3)
    md = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    notes = list(a.note or [])
    for c in cases:
        if c.get("unreadable_value"):
            notes.append(f"{c['case']}: {c['unreadable_value']} scored frame(s) without a readable "
                         f"visibility_m ({c['without_estimate']} without a row), counted as error 1.0")
    a.note = notes
    notes = [f"- {n}" for n in notes]
    text = "\n".join(md) + "\n"
    Path(a.out, "validate.md").write_text(
        "# Validation matrix (`make validate`)\n\n"
        "Mean relative error |V̂ − V| / V over the scored frames with V in each range (frames per "
        "cell), every frame at the visibility_m of estimates.csv (1.0 where it has none); "
        "frames used for fitting are never scored.\n\n" + text + ("\n" + "\n".join(notes) + "\n" if notes else ""))

    with open(Path(a.out, "validate.csv"), "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        head = ["case", "fit_frames", "scored_frames"]
        for top in RANGES:
            head += [f"error_0_{top}", f"frames_0_{top}"]
        head += ["below_range_le_400", "frames_le_400", "reported_above_2000_le_1000", "frames_le_1000",
                 "lambertian_precision", "lambertian_recall", "lambertian_map"]
        w.writerow(head)
        num = lambda x: "" if x is None else f"{x:.4f}"
        for c in cases:
            line = [c["case"], c.get("fit_frames", ""), c.get("scored_frames", "")]
            for cell in c.get("table1") or [{"mean_relative_error": None, "frames": ""}] * len(RANGES):
                line += [num(cell["mean_relative_error"]), cell["frames"]]
            if "table1" in c:
                b, h = c["below_range_le_400"], c["le_1000_reported_above_2000"]
                line += [b["flagged"], b["of"], h["frames"], h["of"]]
            else:
                line += [""] * 4
            lam = c.get("lambertian") or {}
            line += [num(lam.get("precision")), num(lam.get("recall")), lam.get("map", "")]
            w.writerow(line)
        paper = ['paper, "Our method"', "", ""]
        for p in PAPER:
            paper += [f"{p / 100:.4f}", ""]
        w.writerow(paper + [""] * 7)
    sys.stdout.write(text)
    for n in a.note or []:
        print(n)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("reencode")
    s.add_argument("--images", required=True)
    s.add_argument("--index", required=True)
    s.add_argument("--quality", type=int, required=True)
    s.add_argument("--out", required=True)
    s.set_defaults(run=cmd_reencode)

    s = sub.add_parser("split")
    s.add_argument("--index", required=True)
    s.add_argument("--fit", required=True)
    s.add_argument("--test", required=True)
    s.set_defaults(run=cmd_split)

    s = sub.add_parser("highway")
    s.add_argument("--data", required=True, help="the benchmark's PublishedData/ folder")
    s.add_argument("--camera", required=True)
    s.add_argument("--fit-days", type=int, default=10)
    s.add_argument("--out", required=True)
    s.set_defaults(run=cmd_highway)

    s = sub.add_parser("argv")
    s.add_argument("--run-json", required=True)
    s.add_argument("--step", required=True)
    s.add_argument("--expect", required=True, help="the subcommand words, e.g. 'visibility estimate'")
    s.add_argument("--set", nargs=2, action="append", metavar=("OPTION", "VALUE"),
                   help="replace the value of --OPTION (written without its dashes)")
    s.add_argument("--drop", action="append", metavar="OPTION", help="remove --OPTION and its value")
    s.add_argument("--to", required=True)
    s.set_defaults(run=cmd_argv)

    s = sub.add_parser("score")
    s.add_argument("--label", required=True)
    s.add_argument("--estimates", required=True)
    s.add_argument("--truth", required=True, help="an index with the true visibility_m")
    s.add_argument("--scored", required=True, help="the index the estimates were made on")
    s.add_argument("--fit", required=True, help="the index the model was fitted on")
    s.add_argument("--mode", required=True, choices=("labelled", "fog-free"))
    s.add_argument("--map")
    s.add_argument("--mask")
    s.add_argument("--range")
    s.add_argument("--json", required=True)
    s.set_defaults(run=cmd_score)

    s = sub.add_parser("lambertian")
    s.add_argument("--label", required=True)
    s.add_argument("--map", required=True)
    s.add_argument("--mask", required=True)
    s.add_argument("--range", required=True)
    s.add_argument("--json", required=True)
    s.set_defaults(run=cmd_lambertian)

    s = sub.add_parser("table")
    s.add_argument("--out", required=True)
    s.add_argument("--note", action="append")
    s.add_argument("cases", nargs="+")
    s.set_defaults(run=cmd_table)

    a = p.parse_args()
    if getattr(a, "map", None) and not (a.mask and a.range):
        p.error("--map needs --mask and --range")
    try:
        a.run(a)
    except Failure as e:
        print(f"validate.py {a.command}: {e}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
