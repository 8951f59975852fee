# Bash completion for the matscan operator CLI. Everything it offers is read
# from matscan itself, so it stays true as commands and flags change:
#   commands      from `matscan help` (the lines under "commands:")
#   subcommands   from the first line of `matscan CMD --help`, "usage: matscan CMD <a|b>"
#   flags         from `matscan CMD [SUB] --help` (every --flag it names); a flag
#                 written there with an upper-case value (--data DIR) takes a value
#   objects       where the usage names OBJECT, when --data DIR is on the line:
#                 `matscan objects --data DIR --names --prefix CUR` (ids and names)
# Install: source it from ~/.bashrc, or copy it to
# /usr/share/bash-completion/completions/matscan.

_matscan_help() {
  "$@" --help 2>/dev/null
}

_matscan() {
  local prog=${COMP_WORDS[0]} cur=${COMP_WORDS[COMP_CWORD]} prev=""
  ((COMP_CWORD > 0)) && prev=${COMP_WORDS[COMP_CWORD - 1]}
  COMPREPLY=()
  if ((COMP_CWORD == 1)); then
    local commands
    commands=$("$prog" help 2>/dev/null | awk '/^commands:/ {on = 1; next} on && /^  [a-z]/ {print $1} on && /^$/ {exit}')
    COMPREPLY=($(compgen -W "$commands help" -- "$cur"))
    return 0
  fi
  local cmd=${COMP_WORDS[1]} help subs
  help=$(_matscan_help "$prog" "$cmd")
  subs=$(printf '%s\n' "$help" | sed -n '1s/^usage: [^ ]* [^ ]* <\([a-z|-]*\)>.*/\1/p' | tr '|' ' ')
  local -a command=("$prog" "$cmd")
  if [[ -n $subs ]]; then
    if ((COMP_CWORD == 2)); then
      COMPREPLY=($(compgen -W "$subs" -- "$cur"))
      return 0
    fi
    command+=("${COMP_WORDS[2]}")
    help=$(_matscan_help "${command[@]}")
  fi
  if [[ $cur == -* ]]; then
    COMPREPLY=($(compgen -W "$(printf '%s\n' "$help" | grep -oE -- '--[a-z][a-z0-9-]*' | sort -u)" -- "$cur"))
    return 0
  fi
  local data="" i
  for ((i = 2; i < COMP_CWORD; i++)); do
    [[ ${COMP_WORDS[i]} == --data ]] && data=${COMP_WORDS[i + 1]}
  done
  local takes_value=0
  if [[ $prev == --* ]] && printf '%s\n' "$help" | grep -qE -- "${prev}[ =][A-Z]"; then
    takes_value=1
  fi
  if [[ -n $data && ($prev == --object || ($takes_value == 0 && $(printf '%s\n' "$help" | head -n 1) == *OBJECT*)) ]]; then
    # Names are data (whoever submitted a capture chose them): never through
    # compgen -W, which would expand $(...) in them; matched by prefix as
    # plain text and quoted for the line.
    local -a keys
    local key
    mapfile -t keys < <("$prog" objects --data "$data" --names --prefix "$cur" --limit 500 2>/dev/null)
    for key in "${keys[@]}"; do COMPREPLY+=("$(printf '%q' "$key")"); done
    return 0
  fi
  COMPREPLY=($(compgen -f -- "$cur"))
  return 0
}

complete -o filenames -F _matscan matscan
