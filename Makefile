# asbuilt: `make demo` runs the main job on the embedded defaults, `make test` runs the test suite.
VENV ?= .venv
PY := $(VENV)/bin/python
PACKAGES := shared $(sort $(wildcard services/*))
STAMP := $(VENV)/.installed

.PHONY: install demo test up bench clean

$(STAMP): requirements.lock shared/pyproject.toml $(wildcard services/*/pyproject.toml)
	./scripts/system-deps.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install -q --disable-pip-version-check --no-deps $(addprefix -e ,$(PACKAGES))
	$(PY) -m pip check
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(VENV)/bin/asbuilt demo

test: install
	$(VENV)/bin/pytest

up: install
	$(VENV)/bin/asbuilt up

bench: install
	$(VENV)/bin/asbuilt bench bus

clean:
	rm -rf $(VENV) .asbuilt asbuilt-demo
