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

.PHONY: demo test deps lint fixtures peers bench-calib

deps:
	@missing=""; \
	for p in $(DEB_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@command -v $(CARGO) >/dev/null || { echo "error: cargo not found; install a Rust toolchain with rustup first" >&2; exit 1; }

# The main job on the bundled site. Until the site pipeline lands, it generates the synthetic
# site (the one committed under fixtures/site-small) and describes what it wrote.
demo: deps
	$(CARGO) build --release --locked
	./target/release/sitecast synth site --out $(DEMO_DIR)/site --seed 1 --size small
	./target/release/sitecast camera show $(DEMO_DIR)/site/camera.json

# Every test: unit, integration and doc tests of the whole workspace.
test: deps
	$(CARGO) test --workspace --locked

# Formatting and lints, as CI runs them.
lint: deps
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

# Regenerate the committed fixtures (deterministic: the same seed writes the same files).
fixtures: deps
	$(CARGO) run --release --locked -- synth site --out fixtures/site-small --seed 1 --size small

# The peers sitecast is measured against (OpenCV, Open3D/Embree, pydelatin), in .peers/.
PEERS := .peers/bin/python
$(PEERS):
	python3 -m venv .peers
	.peers/bin/pip install -q numpy scipy opencv-python-headless pydelatin tifffile pyproj
peers: $(PEERS)

# Calibration benchmarks (criterion), with OpenCV's calibrateCamera timed on the same corners
# in the same run.
bench-calib: deps $(PEERS)
	SITECAST_PEER_PYTHON=$(CURDIR)/$(PEERS) $(CARGO) bench --locked -p sitecast-calib --bench calibration
