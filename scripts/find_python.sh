#!/usr/bin/env bash
# Print the path of a Python >= 3.12 (and < 3.14: mrcal ships wheels for 3.12/3.13 only).
# Order: python3.13 / python3.12 on PATH that actually run, then pyenv-installed 3.13.x/3.12.x,
# then common install locations. Exits 1 with a clear message if none is found.
set -u
ok() {  # ok PATH -> true if PATH runs and is 3.12 or 3.13
  "$1" -c 'import sys; sys.exit(0 if (3, 12) <= sys.version_info[:2] < (3, 14) else 1)' >/dev/null 2>&1
}
cands=()
for n in python3.13 python3.12; do
  p=$(command -v "$n" 2>/dev/null) && cands+=("$p")
done
if command -v pyenv >/dev/null 2>&1; then
  root=$(pyenv root 2>/dev/null)
  for d in $(ls -d "$root"/versions/3.13.* "$root"/versions/3.12.* 2>/dev/null | sort -rV); do
    cands+=("$d/bin/python")
  done
fi
for d in $(ls -d "$HOME"/.pyenv/versions/3.13.* "$HOME"/.pyenv/versions/3.12.* 2>/dev/null | sort -rV); do
  cands+=("$d/bin/python")
done
cands+=(/usr/local/bin/python3.13 /usr/local/bin/python3.12 /usr/bin/python3.13 /usr/bin/python3.12 python3)
for p in "${cands[@]}"; do
  if ok "$p"; then command -v "$p" 2>/dev/null || echo "$p"; exit 0; fi
done
echo "runecal set-up: no Python 3.12 or 3.13 found (tried python3.13, python3.12, pyenv versions 3.12.*/3.13.*, python3)." >&2
echo "Install one (e.g. 'pyenv install 3.12') and re-run; mrcal ships wheels for 3.12/3.13 only." >&2
exit 1
