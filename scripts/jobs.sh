# Sourced by scripts/candidates.sh and scripts/rates.sh: runs `beckon` job lines, each ending in
# `--out DIR`, PARALLEL at a time (default 2), skipping those whose DIR/report.json exists (a
# rerun resumes), each job's output in DIR/stdout.txt and DIR/stderr.txt.
run_jobs() {
  run() {
    local dir=${1##*--out }
    [ -f "$dir/report.json" ] && return 0 # finished before: resume
    mkdir -p "$dir"
    # shellcheck disable=SC2086
    "$BECKON" $1 >"$dir/stdout.txt" 2>"$dir/stderr.txt" || echo "failed: $1" >&2
  }
  export -f run
  export BECKON
  printf '%s\n' "$@" | xargs -P "${PARALLEL:-2}" -I{} bash -c 'run "$@"' _ {}
}
