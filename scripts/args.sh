# Sourced by the scripts before anything else: checks of their arguments, each failing
# with one line naming the flag and exit code 2.

# value SCRIPT FLAG WHAT [VALUE...]: print the value given after FLAG, or fail when there
# is none (bash's own ${2:?} would exit 1).
value() {
  if [ $# -lt 4 ] || [ -z "$4" ]; then
    echo "$1: $2 needs $3" >&2
    exit 2
  fi
  printf '%s' "$4"
}

# whole SCRIPT FLAG TEXT MIN: print TEXT as a decimal whole number (leading zeros allowed:
# 010 is ten, never octal), or fail if it is not one or is below MIN.
whole() {
  case "$3" in
    ''|*[!0-9]*) echo "$1: $2 must be a whole number, got '$3'" >&2; exit 2 ;;
  esac
  local number=$((10#$3))
  if [ "$number" -lt "$4" ]; then
    echo "$1: $2 must be at least $4, got '$3'" >&2
    exit 2
  fi
  printf '%s' "$number"
}
