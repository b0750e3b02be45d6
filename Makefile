# The two commands of the README:
#   make demo   set up everything (first time: a few minutes) and run the main job
#   make test   set up everything and run every test
.PHONY: setup demo test lint clean
setup:
	@bash tools/setup.sh
demo: setup
	@./agvpm demo
test: setup
	@bash tools/test.sh
lint: setup
	@bash tools/test.sh --lint-only
clean:
	rm -rf build install log .stamps
