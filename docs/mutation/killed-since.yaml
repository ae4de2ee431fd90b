# Survivors of the sampled run that tests added after it catch: each mutant was applied by hand to
# the commit named and the test failed (read by benchmarks/mutation.py; a rerun replaces these).
"dfmpc.agents.shield.xǁDFMPCShieldǁcandidate_input__mutmut_31": >-
  tests/test_safety_path.py::test_the_shields_candidate_input_without_a_plan_is_the_dfmpcs_solve_or_zero
  (b50a45e)
"dfmpc.controllers.base.x_margin_input__mutmut_23": >-
  tests/test_recovery.py::test_margin_input_maximizes_the_smallest_next_margin, the case where the
  ego's speed row binds (b50a45e)
"dfmpc.controllers.base.x_stop_input__mutmut_27": >-
  tests/test_recovery.py::test_margin_input_maximizes_the_smallest_next_margin, the stop at sampling
  times other than 1 s (b50a45e)
"dfmpc.envs.drivers.xǁReactiveDriverǁact__mutmut_51": >-
  tests/test_drivers.py::test_a_reactive_driver_whose_lps_fail_follows_its_last_plan_inside_the_sets
  (7ee39e5)
"dfmpc.envs.drivers.xǁReactiveDriverǁact__mutmut_53": >-
  tests/test_drivers.py::test_a_reactive_driver_whose_lps_fail_follows_its_last_plan_inside_the_sets
  (7ee39e5)
"dfmpc.envs.drivers.xǁReactiveDriverǁact__mutmut_67": >-
  tests/test_drivers.py::test_a_reactive_driver_whose_lps_fail_follows_its_last_plan_inside_the_sets
  (7ee39e5)
