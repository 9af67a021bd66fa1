# sitecast: the README's two commands are `make demo` and `make test`.
# Both first install the Debian packages the build needs when they are missing
# (as root, or through sudo), then build with cargo.

SHELL := /bin/bash
CARGO ?= cargo
# GDAL (headers, library, and gdalinfo/ogrinfo used by the tests), pkg-config to find it,
# and a C toolchain for the -sys crates.
DEB_PACKAGES := libgdal-dev gdal-bin pkg-config gcc g++ libc6-dev make
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
DEMO_DIR ?= out/demo

.PHONY: demo test deps lint fuzz fixtures peers bench-calib bench-scene bench-depth bench-lambertian bench-estimate table1 validate

# Installs the Debian packages of $(1) that are missing.
define install_missing
	@missing=""; \
	for p in $(1); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi
endef

deps:
	$(call install_missing,$(DEB_PACKAGES))
	@command -v $(CARGO) >/dev/null || { echo "error: cargo not found; install a Rust toolchain with rustup first" >&2; exit 1; }

# The main job on the bundled site: `sitecast run` on fixtures/site-small/site.toml —
# calibration from GPS-tagged target views, scene, depth, Lambertian map, visibility model,
# estimates, Table 1 against the series' ground truth, and the HTML report.
SITECAST := ./target/release/sitecast
SITE := fixtures/site-small
demo: deps
	$(CARGO) build --release --locked
	$(SITECAST) run $(SITE)/site.toml --out $(DEMO_DIR)
	@echo "Table 1 on the bundled series (mean relative error of V, images per range):"
	@cat $(DEMO_DIR)/visibility/evaluation/table1.md

# Every test: unit, integration and doc tests of the whole workspace. The report test opens
# the page in Debian's Chromium.
TEST_DEB_PACKAGES := chromium
test: deps
	$(call install_missing,$(TEST_DEB_PACKAGES))
	$(CARGO) test --workspace --locked

# Formatting and lints, as CI runs them.
lint: deps
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

# Fuzzing (issue 15, crates/fuzzing): every parser and reader on FUZZ_ITERATIONS mutated and
# random inputs each; `make test` runs the same campaigns with 2000 inputs. Not part of
# `make test`: the GDAL and file-based campaigns take minutes to hours (README, "Fuzzing").
FUZZ_ITERATIONS ?= 1000000
FUZZ := SITECAST_FUZZ_ITERATIONS=$(FUZZ_ITERATIONS) $(CARGO) test --release --locked
fuzz: deps
	$(FUZZ) -p sitecast-camera -p sitecast-calib -p sitecast-visibility -p sitecast-scene \
	  -p sitecast-geo --test fuzz -- fuzz_ --nocapture
	$(FUZZ) -p sitecast-report --lib -- fuzz_ --nocapture
	$(FUZZ) -p sitecast --bin sitecast -- fuzz_ --nocapture

# Regenerate the committed fixtures (deterministic: the same seed writes the same files).
# The series is 426×240 PNG (JPEG's blocking biases the contrast descriptor), the target
# views are of the same camera.
fixtures: deps
	$(CARGO) build --release --locked
	$(SITECAST) synth site --out $(SITE) --seed 1 --size small
	rm -rf $(SITE)/series $(SITE)/calibration
	$(SITECAST) synth series --site $(SITE) --out $(SITE)/series --downscale 3 --days 2 \
	  --interval-min 30 --fog-images 40 --seed 1 -q
	$(SITECAST) synth views --camera $(SITE)/series/camera.json --out $(SITE)/calibration \
	  --outliers 3 --seed 1 -q

# The peers sitecast is measured against (OpenCV, Open3D/Embree, pydelatin), in .peers/.
PEERS := .peers/bin/python
# Open3D's runtime libraries, for the Embree peer.
PEER_DEB_PACKAGES := python3-venv libusb-1.0-0 libgomp1
$(PEERS): deps
	$(call install_missing,$(PEER_DEB_PACKAGES))
	python3 -m venv .peers
	.peers/bin/pip install -q numpy scipy opencv-python-headless open3d-cpu pydelatin tifffile pyproj
peers: $(PEERS)

# Calibration benchmarks (criterion), with OpenCV's calibrateCamera timed on the same corners
# in the same run.
bench-calib: deps $(PEERS)
	SITECAST_PEER_PYTHON=$(CURDIR)/$(PEERS) $(CARGO) bench --locked -p sitecast-calib --bench calibration

# Scene benchmarks: the terrain TIN on 2001×2001 grids with pydelatin timed on the same grids
# in the same run, and LOD1 extrusion of 10,000 footprints.
bench-scene: deps $(PEERS)
	SITECAST_PEER_PYTHON=$(CURDIR)/$(PEERS) $(CARGO) bench --locked -p sitecast-scene

# Ray casting (criterion): 1920×1080 primary rays into a 2 M-triangle scene, with Embree
# (Open3D's RaycastingScene) timed on the same mesh and rays in the same run.
bench-depth: deps $(PEERS)
	SITECAST_PEER_PYTHON=$(CURDIR)/$(PEERS) $(CARGO) bench --locked -p sitecast-depth

# The Lambertian map over 500 images of 1920×1080 (criterion), against decoding the same
# images alone in the same run, and its peak memory at 100 and 500 images: 8-bit grey PNGs,
# then colour JPEGs (the series are written once under $TMPDIR, about 0.7 GB).
bench-lambertian: deps
	SITECAST_LAMBERTIAN_IMAGES=500 $(CARGO) bench --locked -p sitecast-visibility --bench lambertian
	SITECAST_LAMBERTIAN_IMAGES=500 SITECAST_LAMBERTIAN_FORMAT=jpeg $(CARGO) bench --locked -p sitecast-visibility --bench lambertian

# Visibility estimation's descriptor on 1920×1080 colour JPEGs against decoding the same images
# alone in the same run (it should keep ≥ 90 % of decoding's rate).
bench-estimate: deps
	$(CARGO) bench --locked -p sitecast-visibility --bench estimate

# The paper's Table 1 on a simulated series of the bundled site (4 clear days every 15 min and
# 150 fog and haze images from 50 m to 20 km, 640×360): scene, depth, Lambertian map (eq. 26's
# sinusoid, as the paper), then every model with labelled calibration (fit on V ≤ 1000 m, as
# the paper) and with fog-free calibration (all but fitted, which needs labels); prints one
# Table-1 row per run.
TABLE1_DIR ?= out/table1
TABLE1_MODELS := fitted exponential uniform histogram pixelwise
table1: deps
	$(CARGO) build --release --locked
	$(SITECAST) synth series --site $(SITE) --out $(TABLE1_DIR)/series --downscale 2 -q
	$(SITECAST) mesh --dtm $(SITE)/dtm.tif --buildings $(SITE)/buildings.gpkg \
	  --camera $(TABLE1_DIR)/series/camera.json --radius 1900 --max-error 0.5 --out $(TABLE1_DIR)/scene -q
	$(SITECAST) depth --camera $(TABLE1_DIR)/series/camera.json --scene $(TABLE1_DIR)/scene \
	  --out $(TABLE1_DIR)/depth -q
	$(SITECAST) visibility lambertian --images $(TABLE1_DIR)/series/images \
	  --index $(TABLE1_DIR)/series/index.csv --camera $(TABLE1_DIR)/series/camera.json \
	  --profile sinusoid --sky-mask $(TABLE1_DIR)/depth/sky.png --out $(TABLE1_DIR)/lambertian.tif -q
	@set -e; S="$(TABLE1_DIR)/series"; \
	for mode in labelled fog-free; do for model in $(TABLE1_MODELS); do \
	  if [ $$mode = fog-free ] && [ $$model = fitted ]; then continue; fi; \
	  run="$$mode-$$model"; extra=""; \
	  if [ $$mode = labelled ]; then extra="--fit-max-visibility 1000"; fi; \
	  if [ $$mode = labelled ] && [ $$model = exponential ]; then extra="$$extra --fit-eta"; fi; \
	  $(SITECAST) visibility calibrate --images $$S/images --index $$S/index.csv --camera $$S/camera.json \
	    --depth $(TABLE1_DIR)/depth --lambertian $(TABLE1_DIR)/lambertian.tif --mode $$mode --model $$model \
	    $$extra --out $(TABLE1_DIR)/$$run.json -q > /dev/null; \
	  $(SITECAST) visibility estimate --model $(TABLE1_DIR)/$$run.json --images $$S/images \
	    --index $$S/index.csv --out $(TABLE1_DIR)/$$run.csv -q > /dev/null; \
	  $(SITECAST) visibility evaluate $(TABLE1_DIR)/$$run.csv --index $$S/index.csv \
	    --model $(TABLE1_DIR)/$$run.json --label "$$mode $$model" --out $(TABLE1_DIR)/$$run-eval \
	    | if [ "$$run" = labelled-fitted ]; then sed -n 1,3p; else sed -n 3p; fi; \
	done; done; \
	echo '| paper, "Our method" | 9.0 % | 10.5 % | 28.5 % | 55.8 % | 55.3 % |'

# The validation matrix (issue 14; README "Validation matrix"): the whole visibility chain on the
# bundled series as PNG and as JPEG q75/q85/q95, and on /work/shared/validation/site-b (labelled
# and fog-free, and its Lambertian maps against the truth mask); the real highway camera when
# SITECAST_HIGHWAY_DIR holds it. One Markdown table, also in $(VALIDATE_DIR)/validate.md and
# validate.csv. Not part of `make test`. The scorer runs on Debian's python3 (numpy, PIL, GDAL).
VALIDATE_DIR ?= out/validate
VALIDATE_DEB_PACKAGES := python3-numpy python3-pil python3-gdal python3-scipy
validate: deps
	$(call install_missing,$(VALIDATE_DEB_PACKAGES))
	$(CARGO) build --release --locked
	scripts/validate --out $(VALIDATE_DIR) --bin $(SITECAST)
