# Cost labels, beside fast / slow: what a test starts, so that a run can
# leave out what a machine lacks or take only the expensive kind
# (ctest -LE postgres, ctest -L kill). Included by CTest after a test
# executable's discovered tests (episodic_add_test in CMakeLists.txt), with
# EPISODIC_TESTS (their names) and EPISODIC_BASE_LABELS (fast or slow) set.
#
#   postgres  starts a PostgreSQL server (initdb + pg_ctl in a temporary folder)
#   server    starts the HTTP server (episodic serve) and talks to it
#   browser   drives a headless Chromium (puppeteer-core)
#   kill      kills a process (SIGKILL / SIGTERM, a crashed server) and checks what survived
set(_episodic_cost_rules
    postgres "Postgres|PostgreSQL"
    server "^Serve\\.|^WebPage\\."
    browser "^WebPage\\."
    kill "Kill|Sigkill|Sigterm|Crash")
foreach(_t IN LISTS EPISODIC_TESTS)
  set(_labels ${EPISODIC_BASE_LABELS})
  set(_rules ${_episodic_cost_rules})
  while(_rules)
    list(POP_FRONT _rules _label _regex)
    if(_t MATCHES "${_regex}")
      list(APPEND _labels ${_label})
    endif()
  endwhile()
  set_tests_properties("${_t}" PROPERTIES LABELS "${_labels}")
endforeach()
