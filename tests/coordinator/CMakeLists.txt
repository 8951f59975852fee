# The job system: the protocol clause by clause, uploads, restarts, against
# the real matscan-coordinator on loopback.
matscan_add_test(matscan_protocol_test SOURCES protocol_test.cc LIBS matscan_wire matscan_upload_client LABELS integration)
target_compile_definitions(matscan_protocol_test PRIVATE MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>")
add_dependencies(matscan_protocol_test matscan-coordinator)

matscan_add_test(matscan_upload_test SOURCES upload_test.cc LIBS matscan_wire matscan_upload_client matscan_storage SQLite::SQLite3
  LABELS integration)
target_compile_definitions(matscan_upload_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>")
add_dependencies(matscan_upload_test matscan-coordinator matscan)

# The rig agent uploading to the coordinator (simulated rig, agent, coordinator),
# and a capture through the whole job system to its Dataset (plus a worker).
matscan_add_test(matscan_agent_upload_test SOURCES agent_upload_test.cc
  LIBS matscan_wire matscan_upload_client matscan_proto PkgConfig::MODBUS SQLite::SQLite3 LABELS integration)
target_compile_definitions(matscan_agent_upload_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_agent_upload_test matscan-coordinator matscan-rig-sim matscan-rig-agent matscan-worker matscan)

# matscan-worker against the coordinator.
matscan_add_test(matscan_worker_test SOURCES worker_test.cc LIBS matscan_wire matscan_upload_client SQLite::SQLite3 LABELS integration)
target_compile_definitions(matscan_worker_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>")
add_dependencies(matscan_worker_test matscan-coordinator matscan-worker)

# An object's analysis as a job (two workers) against `matscan analyze`, and a
# training scan.
matscan_add_test(matscan_analysis_job_test SOURCES analysis_job_test.cc
  LIBS matscan_wire matscan_upload_client matscan_proto matscan_storage matscan_geometry matscan_image matscan_render
       matscan_scene PkgConfig::MODBUS SQLite::SQLite3
  LABELS slow)
matscan_uses_rig_programs(matscan_analysis_job_test)
target_compile_definitions(matscan_analysis_job_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>")
add_dependencies(matscan_analysis_job_test matscan-coordinator matscan-worker)

# CURVE, the ZAP allow-list and `matscan keys` (coordinator, worker, CLI).
matscan_add_test(matscan_curve_test SOURCES curve_test.cc LIBS matscan_wire matscan_upload_client matscan_storage
  LABELS integration)
target_compile_definitions(matscan_curve_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>")
add_dependencies(matscan_curve_test matscan-coordinator matscan-worker matscan)

# The task graph's planning over a real JobStore and BlobStore.
matscan_add_test(matscan_planner_test SOURCES planner_test.cc LIBS matscan_coordinator matscan_storage)
target_compile_definitions(matscan_planner_test PRIVATE MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>")

# The fault suite: bounded rounds of random SIGKILLs, SIGTERMs and SIGSTOPs of
# workers (and a fast phase of short-lived workers SIGKILLed), SIGKILLs of the
# coordinator during a batch and its uploads; a TCP proxy that pauses, drops
# and truncates; the database and the blob store full.
matscan_add_test(matscan_fault_test SOURCES fault_test.cc LIBS matscan_wire matscan_upload_client matscan_storage
                 SQLite::SQLite3 LABELS faults)
target_compile_definitions(matscan_fault_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>")
add_dependencies(matscan_fault_test matscan-coordinator matscan-worker matscan)

# matscan retry, cancel and batch submit against the real coordinator (§8.5).
matscan_add_test(matscan_retry_cancel_test SOURCES retry_cancel_test.cc LIBS matscan_wire matscan_upload_client matscan_storage SQLite::SQLite3
  LABELS integration)
target_compile_definitions(matscan_retry_cancel_test PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>")
add_dependencies(matscan_retry_cancel_test matscan-coordinator matscan)

# The fault suite's rig part: emergency stops, controller hangs and dropped
# Modbus connections mid-capture on matscan-rig-sim, the agent uploading.
matscan_add_test(matscan_rig_fault_test SOURCES rig_fault_test.cc
  LIBS matscan_wire matscan_upload_client matscan_proto matscan_storage PkgConfig::MODBUS SQLite::SQLite3 LABELS faults)
matscan_uses_rig_programs(matscan_rig_fault_test)
target_compile_definitions(matscan_rig_fault_test PRIVATE MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>")
add_dependencies(matscan_rig_fault_test matscan-coordinator)
