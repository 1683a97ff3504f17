#!/usr/bin/env bash
# The paper's tables, row by row, at full size (n = 100 trials, N = 100 samples), with the
# authors' imported networks and with this project's shipped ones. Each row is one
# `efe-glean experiment` into results/<table>/<variant>-<model>-<row>/: it resumes where it
# stopped, so the script can be stopped and run again. Progress goes to stderr.
#   launch_scripts/run_tables.sh [ROW-PATTERN]     e.g. 'table3/paper-authors-*'
# The authors' networks are imported first (from ../shared/reference-models) into runs/authors/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$EFE_ROOT"
pattern="${1:-*}"
shared="$EFE_ROOT/../shared"
declare -A AUTHORS=([1]="2d_pftagentdsg 2d_pftdsg pftmazeds_20_3_10"
                    [2]="2d_pftagent_msgs_w2 2d_pft_msgs_w2 pftmazemsgs_80_25_10"
                    [3]="2d_pftagent_rgbdc4s 2d_pft_rgbdc4s pftmazeobsv3s_64_60_12")
for exp in 1 2 3; do
  read -r folder config data <<< "${AUTHORS[$exp]}"
  if [ ! -f "runs/authors/exp$exp.pt" ]; then
    efe-glean import-model "$shared/reference-models/$folder" \
      --config "$shared/reference-models/configs/$config.toml" \
      --data "$shared/reference-data/$data.npy" --out "runs/authors/exp$exp.pt"
  fi
done

row() {  # row NAME EXPERIMENT-ARGUMENTS...
  local name="$1"; shift
  # shellcheck disable=SC2053
  [[ "$name" == $pattern ]] || return 0
  echo "[tables] $name" >&2
  efe-glean experiment "$@" --trials 100 --out "results/$name"
}

for model in authors ours; do
  for variant in paper reference; do
    for exp in 1 2 3; do
      declare "m$exp=$([ "$model" = authors ] && echo "--model runs/authors/exp$exp.pt" || true)"
    done
    # shellcheck disable=SC2086
    {
      row "table2/$variant-$model" --exp 1 --variant "$variant" $m1
      for agent in efe-glean habituation t-glean; do
        row "table3/$variant-$model-$agent" --exp 2 --agent "$agent" --variant "$variant" $m2
      done
      for tau in 60 45 30 15 5 1; do
        row "table4/$variant-$model-tau$tau" --exp 3 --past-window "$tau" --variant "$variant" $m3
      done
      for tau in 45 30 15 5 1; do  # the other reading of tau_p: error regression's window only
        row "table4/$variant-$model-tau$tau-er" --exp 3 --past-window "$tau" \
          --past-window-scope er --variant "$variant" $m3
      done
    }
  done
done
