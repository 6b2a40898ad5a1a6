# harvest_view_planning — one-command setup, demo, tests and benchmarks.
#   make demo    set up what is missing, then run the demo (writes into out/demo)
#   make test    set up what is missing, then run every test
#   make bench   set up what is missing, then run the benchmarks (docs/BENCHMARKS.md)
#   make bench-scaling  Ray workers and torchrun ranks against one process (docs/BENCHMARKS.md)
#   make mutation  break each safety, honesty and metric guard on purpose; the unit tests must notice
# `make setup` is idempotent: a second run on a set-up machine only checks and takes seconds.
SHELL := /bin/bash
.DEFAULT_GOAL := demo

VENV  := .venv
WS    := .catkin_ws
STAMP := .setup
SUDO  := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

# Debian bookworm's ROS 1 (ros_comm 1.15) and the libraries built against its numpy.
APT_PACKAGES := python3-rospy python3-rosbag python3-rostest python3-roslaunch python3-tf2-ros \
  python3-cv-bridge python3-sensor-msgs python3-geometry-msgs python3-pykdl catkin \
  ros-message-generation ros-message-runtime python3-genpy python3-genmsg ros-core python3-rosmsg \
  python3-rostopic python3-rosnode python3-rosservice python3-venv python3-pip python3-opencv \
  python3-tf2-geometry-msgs ros-std-msgs ros-sensor-msgs ros-geometry-msgs python3-std-msgs \
  ros-std-srvs python3-std-srvs ros-trajectory-msgs python3-trajectory-msgs \
  ros-visualization-msgs python3-visualization-msgs python3-message-filters \
  ros-robot-state-publisher python3-h5py python3-yaml python3-tf2-msgs python3-rosgraph-msgs \
  rosbash tf2-tools ros-image-view \
  rviz xvfb xauth

CATKIN_INPUTS := CMakeLists.txt package.xml setup.py $(wildcard msg/*.msg srv/*.srv)

.PHONY: setup apt demo test yolo bench bench-scaling mutation model clean
setup: apt $(STAMP)/venv $(STAMP)/catkin

# Checks with dpkg-query (well under a second); installs only what is missing.
apt:
	@missing=$$(dpkg-query -W -f='$${db:Status-Abbrev} $${Package}\n' $(APT_PACKAGES) 2>/dev/null \
	  | awk '$$1=="ii"{print $$2}' | sort | comm -13 - <(tr ' ' '\n' <<<"$(APT_PACKAGES)" | grep . | sort)); \
	if [ -n "$$missing" ]; then \
	  echo "[setup] installing Debian packages:" $$missing; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y --no-install-recommends $$missing; \
	else echo "[setup] Debian packages: all present"; fi

$(STAMP)/venv: requirements.txt
	@mkdir -p $(STAMP)
	@[ -x $(VENV)/bin/python ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(VENV)/bin/pip install --disable-pip-version-check -q -r requirements.txt
	@touch $@

$(STAMP)/catkin: $(STAMP)/venv $(CATKIN_INPUTS)
	@mkdir -p $(WS)/src
	@ln -sfn "$(CURDIR)" $(WS)/src/harvest_view_planning
	# catkin's cmake needs catkin_pkg, which only the venv's python has: build with it activated.
	source $(VENV)/bin/activate && cd $(WS) && catkin_make -DPYTHON_EXECUTABLE=$(CURDIR)/$(VENV)/bin/python \
	  -DCATKIN_ENABLE_TESTING=OFF > build.log 2>&1 || { tail -40 build.log; exit 1; }
	@touch $@
	@echo "[setup] catkin workspace built in $(WS)"

demo: setup
	./env.sh hvp demo --out out/demo

# The unit and ros tiers on two pytest processes (each module's tests on one: they share its
# fixtures, test_parallel's Ray cluster among them), then the rostests one at a time with nothing
# beside them: their rate checks and 10 Hz streams are on wall time. Both run, whatever the first
# gives, and either one failing fails make test.
test: setup yolo
	@./env.sh python -m pytest -n 2 --dist loadfile test/unit test/ros; unit=$$?; \
	./env.sh python -m pytest test/rostest; ros=$$?; \
	echo "[test] test/unit + test/ros: exit $$unit; test/rostest: exit $$ros"; \
	[ $$unit = 0 ] && [ $$ros = 0 ]

# The optional Ultralytics extra (AGPL-3.0; see requirements-yolo.txt): detector_node ~yolo and
# hvp detect confidence --yolo run a YOLO weights file of your own. make test installs it too.
yolo: $(STAMP)/yolo
$(STAMP)/yolo: $(STAMP)/venv requirements-yolo.txt
	$(VENV)/bin/pip install --disable-pip-version-check -q -r requirements-yolo.txt
	@touch $@

bench: setup
	./env.sh hvp bench --write docs/BENCHMARKS.md

# Scaling out (docs/BENCHMARKS.md, its own section; a few minutes): hvp evaluate --scenes 20 on 2 Ray
# workers against one process, Ray's start-up, hvp train on 2 torchrun CPU ranks against one.
bench-scaling: setup
	./env.sh hvp bench --scaling --write docs/BENCHMARKS.md

# Each mutation in test/mutation/mutations.py, applied to a scratch copy of the tree, must make
# the unit tests named for it fail (about a minute); non-zero exit if one survives or is stale.
mutation: setup
	./env.sh python test/mutation/run.py

# Remake models/act_pepper.pt (about 2 h 45 min on 2 CPU cores). The motion: 800 expert
# demonstrations of pepper with DART noise and deeper goals, half of them on plants that move (four
# collections of 200, ~11-20 min each on one core), 10000 training steps on torch's default two
# threads (35 min on an idle machine). The stop rule: 270 DART demonstrations of the nine crops and
# 370 true-DAgger episodes of that pepper policy (nine crops static and moving, pepper static; ~8-19
# min each on two workers), then 4000 steps that train the done head alone (trained_parts:
# done_head, 5-7 min; the motion stays bit for bit), then the stop rule chosen on the val split
# (hvp tune-stop --checkpoint runs/done_crops_c_s1/policy_last.pt --scenes 90 --crop all, and
# --scenes 100: the rule with the most stops at an ideal view over the two) and the refusal hold
# (hvp evaluate --split val --refusal-hold N, session 13) set in the checkpoint (weights unchanged).
# Deterministic for a given machine, thread count and library versions.
DONE_DATA = --data data/pepper_dart200 --data data/pepper_dart_moving200 --data data/pepper_dart_s600 \
	--data data/pepper_dart_moving_s800 --data data/crops_dart_s1400 --data data/crops_dart_moving_s1600 \
	--data data/crops_dagger_s1800 --data data/crops_dagger_moving_s2000 --data data/pepper_dagger_s2200
model: setup
	./env.sh hvp collect --episodes 200 --seed 0 --crop pepper --noise 1.5 --goal-depth 0.3 --out data/pepper_dart200
	./env.sh hvp collect --episodes 200 --seed 200 --crop pepper --noise 1.5 --goal-depth 0.3 --disturbance sway+offset --out data/pepper_dart_moving200
	./env.sh hvp collect --episodes 200 --seed 600 --crop pepper --noise 1.5 --goal-depth 0.3 --out data/pepper_dart_s600
	./env.sh hvp collect --episodes 200 --seed 800 --crop pepper --noise 1.5 --goal-depth 0.3 --disturbance sway+offset --out data/pepper_dart_moving_s800
	OMP_NUM_THREADS=2 ./env.sh hvp train --data data/pepper_dart200 --data data/pepper_dart_moving200 --data data/pepper_dart_s600 --data data/pepper_dart_moving_s800 --config config/experiments/act_800.yaml --out runs/train_800_s1 --seed 1
	./env.sh hvp collect --episodes 135 --seed 1400 --crop all --noise 1.5 --goal-depth 0.3 --workers 2 --out data/crops_dart_s1400
	./env.sh hvp collect --episodes 135 --seed 1600 --crop all --noise 1.5 --goal-depth 0.3 --disturbance sway+offset --workers 2 --out data/crops_dart_moving_s1600
	./env.sh hvp collect --dagger runs/train_800_s1/policy_last.pt --episodes 135 --crop all --seed 1800 --workers 2 --out data/crops_dagger_s1800
	./env.sh hvp collect --dagger runs/train_800_s1/policy_last.pt --episodes 135 --crop all --seed 2000 --disturbance sway+offset --workers 2 --out data/crops_dagger_moving_s2000
	./env.sh hvp collect --dagger runs/train_800_s1/policy_last.pt --episodes 100 --crop pepper --seed 2200 --workers 2 --out data/pepper_dagger_s2200
	OMP_NUM_THREADS=2 ./env.sh hvp train --init runs/train_800_s1/policy_last.pt $(DONE_DATA) --config config/experiments/act_done_crops.yaml --out runs/done_crops_c_s1 --seed 1
	./env.sh scripts/ship_checkpoint runs/done_crops_c_s1/policy_last.pt models/act_pepper.pt done_threshold=0.5 done_patience=2 done_max_twist=0.0 done_run_on=4 refusal_hold_steps=4
	cp runs/done_crops_c_s1/metrics.json models/act_pepper.metrics.json

clean:
	rm -rf $(WS) $(STAMP) out
