# A content pipeline: one make target per asset (assets/<name>.toml -> out/<name>/manifest.json).
#
#   make                 bake every asset that changed (make's own dependency check)
#   make out/sky/manifest.json
#   make ci              the CI batch (ci-batch.sh): every asset in parallel, JSON report, exit 1 on failure
#   make clean
#
# Two levels of incrementality: make skips an asset whose config is older than its manifest, and
# `bake run` itself recomputes only the graph nodes whose content hash changed (the cache is shared
# by every asset: a DFG table two assets both use is computed once). `touch` marks the manifest
# up to date even when bake found nothing to change (it does not rewrite identical files).

BAKE ?= bake
OUT ?= out
ASSETS := $(basename $(notdir $(wildcard assets/*.toml)))
MANIFESTS := $(ASSETS:%=$(OUT)/%/manifest.json)

.PHONY: all ci plan clean
all: $(MANIFESTS)

$(OUT)/%/manifest.json: assets/%.toml
	$(BAKE) run $< --out $(OUT)/$*
	touch $@

plan:
	@for a in $(ASSETS); do $(BAKE) plan assets/$$a.toml; done

ci:
	BAKE="$(BAKE)" OUT="$(OUT)/ci" ./ci-batch.sh

clean:
	rm -rf $(OUT)

# The same build through a warm `bake server` (docs/server.md): the command lines do not change,
# each `bake` becomes a thin client of one warm process (warp and the kernels loaded once);
# `make server` starts it, builds in parallel, and stops it.
.PHONY: server
server:
	$(BAKE) server start --idle-timeout 300
	$(MAKE) all -j2; status=$$?; $(BAKE) server stop; exit $$status
