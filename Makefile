# flat360 — the two-command quick start is `make demo` then `make test`.
# Every target installs the system packages it needs first (scripts/install-deps.sh is
# idempotent and silent when everything is present).

CARGO ?= cargo
BIN := target/release/flat360
DEMO := demo-out

.PHONY: all deps build demo test lint fmt clean bench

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
