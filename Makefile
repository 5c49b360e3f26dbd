# flat360 — the two-command quick start is `make demo` then `make test`.
# Every target installs the system packages it needs first (scripts/install-deps.sh is
# idempotent and silent when everything is present).

CARGO ?= cargo
BIN := target/release/flat360
DEMO := demo-out

.PHONY: all deps build demo test lint fmt clean bench bench-serve bench-report bench-cluster capacity install soak fuzz

all: build

deps:
	@bash scripts/install-deps.sh

build: deps
	$(CARGO) build --release --locked

demo: build
	@bash scripts/demo.sh $(BIN) $(DEMO)

lint: deps
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --all-targets -- -D warnings

test: deps lint
	$(CARGO) test --release --locked

fmt:
	$(CARGO) fmt --all

clean:
	$(CARGO) clean
	rm -rf $(DEMO) tests/golden-mismatch

bench: build
	@bash bench/run.sh

# Only the examiner's workstation part of the benchmark (flat360 serve over HTTP).
bench-serve: build
	@bash bench/serve.sh

# Cluster throughput: an archive backlog by one instance on one core vs two on a core each,
# through a real nats-server (target: two ≥ 1.8× as fast).
bench-cluster: build
	@bash bench/cluster.sh

# Live capacity: simulated RTSP cameras held by one daemon against one ffmpeg v360 per camera
# (~15 min; HOLD_SECONDS=10 MAX_N=2 for a short check). Not part of `make test`.
capacity: build
	@bash bench/capacity.sh

# The report of a daemon's day: 100,000 outputs to PDF and HTML, timed (OUTPUTS=N for another size).
bench-report: deps
	@bash bench/report.sh

# Puts the binary, the systemd unit and an example configuration in place, and creates the
# service user and its folders (run as root). Enable with: systemctl enable --now flat360
PREFIX ?= /usr/local
install: build
	install -D -m 0755 $(BIN) $(DESTDIR)$(PREFIX)/bin/flat360
	install -D -m 0644 systemd/flat360.service $(DESTDIR)/etc/systemd/system/flat360.service
	@if [ ! -e $(DESTDIR)/etc/flat360/cameras.toml ]; then \
	  install -D -m 0644 config/ceiling-fisheye.toml $(DESTDIR)/etc/flat360/cameras.toml; fi
	@if [ -z "$(DESTDIR)" ]; then \
	  id flat360 >/dev/null 2>&1 || useradd --system --home /var/lib/flat360 --shell /usr/sbin/nologin flat360; \
	  install -d -o flat360 -g flat360 -m 0750 /var/lib/flat360 /var/cache/flat360; \
	  systemctl daemon-reload 2>/dev/null || true; fi
	@echo "installed; edit /etc/flat360/cameras.toml, then: systemctl enable --now flat360"

soak: build
	@bash bench/soak.sh

# Every parser of outside bytes under AFL++ for a short pass (FUZZ_SECONDS=1200 for long runs).
fuzz: deps
	@bash scripts/fuzz.sh
