# Software automation: a CI pipeline as a behavior tree of std_srvs/Trigger
# service calls. Build (its response message, the artifact name, is stored on the
# blackboard and logged), run the flaky test suite up to 3 times, then deploy the
# artifact within a deadline (short, so the example's tests run fast; a real
# pipeline would allow minutes). Ends SUCCESS once deployed; any step that fails
# fails the pipeline (FAILURE, naming the step).
blackboard: {artifact: ""}
root:
  sequence:
    name: pipeline
    children:
      - action: {name: build, service: ci/build, type: std_srvs/srv/Trigger, timeout: 20,
                 store: {artifact: "response.message"}}
      - log: {name: report_build, message: "built ${artifact}", level: info}
      - retry:
          name: flaky_tests
          attempts: 3
          child:
            action: {name: run_tests, service: ci/test, type: std_srvs/srv/Trigger, timeout: 20}
      - timeout:
          name: deploy_deadline
          seconds: 1.5
          child:
            action: {name: deploy, service: ci/deploy, type: std_srvs/srv/Trigger, timeout: 60}
      - log: {name: report_deploy, message: "deployed ${artifact}", level: info}
