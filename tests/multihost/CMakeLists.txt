# Many machines on one box: the coordinator, two workers and a rig (simulator
# + agent) each in a Linux network namespace of their own, joined by a bridge;
# CURVE on; partitions, a host lost, the coordinator's host restarted. Needs
# root (CAP_NET_ADMIN) and iproute2; skipped with a message otherwise.
matscan_add_test(matscan_multihost_test SOURCES multihost_test.cc LIBS SQLite::SQLite3 LABELS multihost slow)
matscan_uses_rig_programs(matscan_multihost_test)
target_compile_definitions(matscan_multihost_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>")
add_dependencies(matscan_multihost_test matscan-coordinator matscan-worker)
