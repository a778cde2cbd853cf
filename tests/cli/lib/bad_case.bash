# Sourced by the bad-input CLI tests. Defines `bad`, which runs one failing command twice
# (a fresh output path, then an existing file) and checks the project's rule for bad
# input: exactly one line on stderr containing EXPECTED_TEXT, a non-zero exit status,
# nothing on stdout, no file (nor temporary file) appearing in $O, and the existing
# output file byte-identical afterwards.
# Usage: bad_setup EXT ...   (after BIN, S, SRC and PY are set) makes the inputs of
#        make_inputs.py in D=$S/in and, in O=$S/out, one existing.<EXT> per extension;
#        bad NAME EXPECTED_TEXT EXT -- command ... with OUT where the output path goes.
cases=0 failures=0
bad_setup() {
  rm -rf "$S" && mkdir -p "$S"
  D=$S/in O=$S/out
  mkdir -p "$O"
  "$PY" -W ignore "$SRC/tests/cli/make_inputs.py" "$D" || { echo "FAIL: make_inputs.py"; exit 1; }
  local ext
  for ext in "$@"; do cp "$D/image.nii.gz" "$O/existing.$ext"; done
}
bad() {
  local name=$1 expect=$2 ext=$3
  shift 4
  cases=$((cases + 1))
  local round
  for round in fresh existing; do
    local out="$O/$name.$ext"
    [ "$round" = existing ] && out="$O/existing.$ext"
    local sum_before listing_before
    sum_before=$(md5sum <"$O/existing.$ext")
    listing_before=$(ls -A "$O" | sort)
    local cmd=() a
    for a in "$@"; do cmd+=("${a//OUT/$out}"); done
    "${cmd[@]}" >"$S/stdout" 2>"$S/stderr"
    local rc=$? problems=""
    [ "$rc" -ne 0 ] || problems+=" exit status 0;"
    [ "$(wc -l <"$S/stderr")" -eq 1 ] || problems+=" stderr has $(wc -l <"$S/stderr") lines;"
    [ ! -s "$S/stdout" ] || problems+=" stdout not empty;"
    grep -qi -- "$expect" "$S/stderr" || problems+=" stderr lacks '$expect';"
    [ "$(ls -A "$O" | sort)" = "$listing_before" ] || problems+=" files appeared: $(comm -13 <(echo "$listing_before") <(ls -A "$O" | sort) | tr '\n' ' ');"
    [ "$(md5sum <"$O/existing.$ext")" = "$sum_before" ] || problems+=" existing output changed;"
    if [ -n "$problems" ]; then
      echo "FAIL [$name/$round]:$problems"
      sed 's/^/    stderr: /' "$S/stderr"
      failures=$((failures + 1))
      rm -f "$O/$name.$ext"
      return
    fi
  done
  echo "ok   [$name] $(cat "$S/stderr")"
}
