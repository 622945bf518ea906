#!/usr/bin/env bash
# Regenerate every reference output in results/ from the shipped problems, as a user would (run from the
# repository root, in the environment the README installs). The crank tables (CSV) are git-ignored; the
# JSON records and figures are what git keeps: `git diff --stat results/` then shows what changed.
set -euo pipefail
cd "$(dirname "$0")/.."
run() { echo "+ capaman-opt $*" >&2; capaman-opt "$@" >/dev/null || [ $? -eq 3 ]; }  # 3: infeasible, documented

run simulate                                                    # results/paper_fig4/
run optimise problems/min_peak_vertical.toml
for p in quake_elcentro_horizontal quake_elcentro_horizontal_fast quake_elcentro_vertical quake_elcentro_combined \
         quake_elcentro_window_in_motion quake_oak_out_of_reach; do
    run quake check --problem "problems/$p.toml"
done
run quake fit --problem problems/quake_elcentro_horizontal_fast.toml
# the two playbacks play the vertical check's table (written above, git-ignored)
run playback results/quake_elcentro_vertical/crank_table.csv --problem problems/quake_elcentro_vertical.toml --compare-feedforward \
    --out results/playback_quake
run playback results/quake_elcentro_vertical/crank_table.csv --problem problems/quake_elcentro_vertical.toml --servo-period 0.004 \
    --mass-error 0.2 --compensate 3 --out results/playback_compensate   # issue 22's case, compensated
run quake survey --problem problems/survey_catalogue.toml --out results/survey_shipped --workers 2
run optimise problems/excitation.toml                           # results/excitation/
run playback --problem problems/playback_excitation.toml        # results/playback_excitation/
run identify results/playback_excitation/played.csv --out results/identify_excitation
