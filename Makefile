# Two commands do everything on a fresh machine: `make demo` and `make test`.
# Both bootstrap the virtual environment through `make setup` (idempotent).

PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-complete
PKGS := ewb_msgs_py ewb_runtime ewb_plant ewb_controller ewb_vehicle ewb_sim ewb_recorder \
	ewb_bringup ewb_testing
# Regular (non-editable) installs: an editable install of an ament_python package follows its
# setup.cfg and hides the console scripts under .venv/lib/<pkg>/. Any source change reinstalls.
PKG_FILES := $(shell find $(PKGS) -type f \( -name '*.py' -o -name '*.yaml' -o -name '*.cfg' \
	-o -name 'package.xml' -o -path '*/resource/*' \) -not -path '*/build/*' 2>/dev/null)

.PHONY: setup demo test lint bench faults longrun reproduce bags clean campaign check-law \
	campaign-vehicle

setup: $(STAMP)

$(STAMP): requirements.txt constraints.txt $(PKG_FILES)
	@# nftables for the fault campaign's network partition (needs root; skipped otherwise).
	@if [ "$$(id -u)" = 0 ] && ! command -v nft >/dev/null && command -v apt-get >/dev/null; then \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -q nftables >/dev/null || \
		echo "make setup: nftables not installed; the partition test will be skipped"; fi
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt -c constraints.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation \
		--force-reinstall $(foreach p,$(PKGS),./$(p))
	rm -rf $(foreach p,$(PKGS),$(p)/build $(p)/*.egg-info)
	$(PY) tools/ros2_run_layout.py $(PKGS)
	touch $(STAMP)

# Severe braking at mu_p 0.6 through the ROS 2 nodes (separate processes, lockstep over DDS).
demo: setup
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/ewb-bringup --mode lockstep --mu 0.6 \
		--force 30000 --out out/demo --overwrite

# Strict typing for the physics, the laws and the interface contract; the rest in mypy's default
# mode; ruff on everything (configuration: mypy.ini, ruff.toml).
STRICT := $(addprefix ewb_msgs_py/ewb_msgs_py/,names.py cdr.py interface.py) \
	$(addprefix ewb_plant/ewb_plant/,params.py model.py discretize.py simulator.py friction.py \
	time_table.py driver.py actuator.py) \
	$(addprefix ewb_controller/ewb_controller/,base.py asmc.py estimator.py reference.py \
	full_smc.py pi_baseline.py factory.py demand_profiles.py inputs.py) \
	$(addprefix ewb_vehicle/ewb_vehicle/,params.py tyre.py road.py vehicle.py abs.py corners.py \
	run.py metrics.py spec.py)
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy --strict --follow-imports=silent $(STRICT)
	$(VENV)/bin/mypy --follow-imports=silent ewb_runtime/ewb_runtime ewb_bringup/ewb_bringup \
		ewb_sim/ewb_sim ewb_recorder/ewb_recorder ewb_plant/ewb_plant ewb_controller/ewb_controller \
		ewb_vehicle/ewb_vehicle

# Two pytest workers, one per core: the lockstep and offline tests' verdicts do not depend on
# the load, and each worker has a DDS domain of its own. TEST_WORKERS=0 runs in one process.
TEST_WORKERS ?= 2

test: setup lint
	$(PY) -m pytest -n $(TEST_WORKERS) --dist worksteal

bench: setup faults
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_batch.py
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(PY) bench/bench_ros.py
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(PY) bench/bench_vehicle.py --repeat 3
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(PY) bench/bench_recorder.py

# The fault campaign on the wall clock: each fault repeated, distributions beside the host's
# own stalls (out/bench/faults.json; the lockstep campaign in make test is the exact one).
faults: setup
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(PY) bench/bench_faults.py --repeat 5

# Bounded memory over a 10 min realtime run with the recorder: out/bench/longrun.json.
longrun: setup
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(PY) bench/bench_longrun.py --minutes 10

# The robustness campaign of the README: 1e5+ scenarios on a local Dask cluster.
# Resumes where it stopped; out/campaign/summary.json and map_*.png hold the answer.
campaign: setup
	$(VENV)/bin/ewb-sim sweep --spec ewb_sim/ewb_sim/specs/campaign.yaml --out out/campaign
	$(VENV)/bin/ewb-sim sweep --spec ewb_sim/ewb_sim/specs/campaign_calibrated.yaml \
		--out out/campaign_calibrated

# The whole conformance battery of one law (any --controller value: LAW=pkg.mod:Class, an
# entry point, external:/NODE for a node you started): out/check/LAW/report.md. make test runs
# the battery's quick subset (tests/test_check.py, tests/test_check_external.py).
LAW ?= asmc
check-law: setup
	$(VENV)/bin/ewb-check --controller $(LAW) --out out/check/$(subst /,_,$(subst :,_,$(LAW))) \
		--overwrite

# The vehicle campaigns of docs/campaigns.md: 75 draws of the four corners' pad friction and
# screw efficiency, each stopped from 100 km/h on dry and on wet asphalt (150 stops, the
# rule-based ABS), with a realistic spread and with the driver guard's whole range. Each resumes
# where it stopped; out/campaign_vehicle*/summary.json hold the answer.
VEHICLE_CAMPAIGN := --vehicle --surfaces dry_asphalt,wet_asphalt --speeds-kmh 100 --samples 75 \
	--seed 1 --abs rule
campaign-vehicle: setup
	$(VENV)/bin/ewb-sim sweep $(VEHICLE_CAMPAIGN) --mu-spread 0.3:0.42 --eta-spread 0.6:0.7 \
		--out out/campaign_vehicle
	$(VENV)/bin/ewb-sim sweep $(VEHICLE_CAMPAIGN) --mu-spread 0.2:0.6 --eta-spread 0.585:0.715 \
		--out out/campaign_vehicle_wide

reproduce: setup
	$(VENV)/bin/ewb-sim reproduce --out out/reproduce --overwrite

# Re-record the reference bags in bags/ through the ROS closed loop.
bags: setup
	bags/record.sh

clean:
	rm -rf $(VENV) out build install log
