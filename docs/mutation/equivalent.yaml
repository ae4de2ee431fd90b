# Survivors that cannot change an applied input, a plan or a reported verdict, each with the reason
# (read by benchmarks/mutation.py; the other survivors are listed as missing tests).
"dfmpc.controllers.base.x_margin_input__mutmut_89": >-
  unreachable: the second LP (without the ego's speed rows) is always feasible, since U is non-empty
  (checked when the scenario is built) and the margin s is free below, so emergency_input is never
  reached
"dfmpc.controllers.base.x_project_onto_input_set__mutmut_41": >-
  error text: the field named by the error least_distance_point raises for an empty set, and U is
  checked non-empty when the scenario is built
"dfmpc.controllers.filter.xǁSafetyFilterǁreplace__mutmut_73": >-
  timing only: the replaced step's reported solve time leaves out the replacement's solve; its input,
  plan and verdicts are the same
"dfmpc.controllers.qp_projection.xǁQPProjectionǁ_polish__mutmut_36": >-
  a label: the polished anchor's source names it in the step's info; the only decision on a source,
  source == "candidate", is False for both "qp" and None
"dfmpc.controllers.qp_projection.xǁQPProjectionǁ_polish__mutmut_77": >-
  a diagnostic: info["proved"] of a polished answer (whether the KKT test proved it exact) is reported,
  never read; the input and the plan are the same
"dfmpc.controllers.qp_projection.xǁQPProjectionǁ_towards_end__mutmut_63": >-
  the same answer: at a proposal equal to the end e, > sends it to the segment with t = 1 (the end's
  policy, its first input set to a = e) and >= to the end's policy itself; both apply e with the end's
  policy, only the label ("passed" or "projected") differs
