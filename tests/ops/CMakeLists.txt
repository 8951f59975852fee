# The deployment files of ops/ (systemd units, the Slurm array job, the
# Kubernetes Deployment) checked against the programs they start.
foreach(check systemd slurm k8s)
  add_test(NAME Deploy.${check}
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy_test.sh ${check} ${PROJECT_SOURCE_DIR}
                   $<TARGET_FILE:matscan-coordinator> $<TARGET_FILE:matscan-worker>
                   $<TARGET_FILE:matscan-rig-agent> $<TARGET_FILE:matscan>)
  set_tests_properties(Deploy.${check} PROPERTIES LABELS integration SKIP_RETURN_CODE 77 TIMEOUT 120)
endforeach()

# The array job under a real single-node Slurm started by the test (as root;
# skipped with a message where Slurm cannot start). Its own waits are bounded
# well inside the timeout, so its cleanup (Slurm's daemons, the array's
# processes) always runs.
add_test(NAME Slurm.WorkerArrayRunsABatch
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm_test.sh ${PROJECT_SOURCE_DIR}
                 $<TARGET_FILE:matscan-coordinator> $<TARGET_FILE:matscan-worker> $<TARGET_FILE:matscan-rig-sim>
                 $<TARGET_FILE:matscan-rig-agent> $<TARGET_FILE:matscan>)
set_tests_properties(Slurm.WorkerArrayRunsABatch PROPERTIES LABELS integration SKIP_RETURN_CODE 77 TIMEOUT 900)
