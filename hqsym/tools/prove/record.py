"""What ``hqsym prove`` checks a run against, written by ``hqsym prove --record``
(hqsym.tools.prove.gate.record_source): do not edit by hand. ADMITS: sha256 of each
accepted admit's normalised text -> its id (gate.generator_admits); COVERAGE:
entry/precision -> the statement coverage [%] recorded for DESIGN (the sha256 of its
describe()); SCOPE: each
externally visible function (hqsym's names) -> the entries that reached it, FILES its
file; ENTRIES: the recorded entry points."""

from __future__ import annotations

import json
from typing import Any

RECORD: dict[str, Any] = json.loads("""
{
 "admits": {},
 "coverage": {
  "api/double": 81.9,
  "api/float32": 81.9,
  "cf_update/float32": 98.1,
  "diagnostics/double": 100.0,
  "diagnostics/float32": 99.9,
  "init/double": 98.9,
  "init/float32": 98.9,
  "jump_test/double": 78.9,
  "jump_test/float32": 80.1,
  "law_eval/double": 99.2,
  "law_eval/float32": 99.2,
  "params_valid/double": 100.0,
  "params_valid/float32": 100.0,
  "plant_step/double": 100.0,
  "plant_step/float32": 100.0,
  "set_logic/double": 74.0,
  "set_logic/float32": 74.0,
  "set_params/double": 97.3,
  "set_params/float32": 97.3,
  "update/double": 87.2,
  "update/float32": 87.2,
  "update_any/double": 89.0,
  "update_any/float32": 89.0,
  "update_params/double": 91.0,
  "update_params/float32": 91.0,
  "update_retuned/double": 90.2,
  "update_retuned/float32": 90.2,
  "update_two_steps/double": 87.2,
  "update_two_steps/float32": 87.2
 },
 "design": "6f7c45581569bdd3cd6229717c147ee2c6da018c0ad5363e98ef36c3e24a7c65",
 "entries": [
  "update",
  "update_two_steps",
  "update_params",
  "update_retuned",
  "jump_test",
  "init",
  "set_params",
  "params_valid",
  "update_any",
  "set_logic",
  "law_eval",
  "api",
  "diagnostics",
  "plant_step",
  "cf_update"
 ],
 "files": {
  "hqsym_abi_version": "hqsym_runtime.c",
  "hqsym_abi_version_f32": "hqsym_runtime.c",
  "hqsym_cf_apply_staged": "hqsym_crazyflie.c",
  "hqsym_cf_apply_written": "hqsym_crazyflie.c",
  "hqsym_cf_check": "hqsym_crazyflie.c",
  "hqsym_cf_defaults": "hqsym_crazyflie.c",
  "hqsym_cf_init": "hqsym_crazyflie.c",
  "hqsym_cf_param": "hqsym_crazyflie.c",
  "hqsym_cf_param_count": "hqsym_crazyflie.c",
  "hqsym_cf_param_name": "hqsym_crazyflie.c",
  "hqsym_cf_params_written": "hqsym_crazyflie.c",
  "hqsym_cf_staging_written": "hqsym_crazyflie.c",
  "hqsym_cf_test": "hqsym_crazyflie.c",
  "hqsym_cf_update": "hqsym_crazyflie.c",
  "hqsym_control_law": "hqsym_control_law.c",
  "hqsym_control_law_f32": "hqsym_control_law_f32.c",
  "hqsym_control_law_flat": "hqsym_control_law.c",
  "hqsym_control_law_flat_f32": "hqsym_control_law_f32.c",
  "hqsym_diagnostics": "hqsym_diagnostics.c",
  "hqsym_diagnostics_f32": "hqsym_diagnostics_f32.c",
  "hqsym_init": "hqsym_runtime.c",
  "hqsym_init_f32": "hqsym_runtime.c",
  "hqsym_jump_test": "hqsym_jump_test.c",
  "hqsym_jump_test_f32": "hqsym_jump_test_f32.c",
  "hqsym_law_eval": "hqsym_runtime.c",
  "hqsym_law_eval_batch": "hqsym_runtime.c",
  "hqsym_law_eval_batch_f32": "hqsym_runtime.c",
  "hqsym_law_eval_f32": "hqsym_runtime.c",
  "hqsym_params_default": "hqsym_runtime.c",
  "hqsym_params_default_f32": "hqsym_runtime.c",
  "hqsym_params_valid": "hqsym_params_valid.c",
  "hqsym_params_valid_f32": "hqsym_params_valid_f32.c",
  "hqsym_plant_step": "hqsym_plant_step.c",
  "hqsym_plant_step_f32": "hqsym_plant_step_f32.c",
  "hqsym_real_size": "hqsym_runtime.c",
  "hqsym_real_size_f32": "hqsym_runtime.c",
  "hqsym_reset": "hqsym_runtime.c",
  "hqsym_reset_f32": "hqsym_runtime.c",
  "hqsym_set_logic": "hqsym_runtime.c",
  "hqsym_set_logic_f32": "hqsym_runtime.c",
  "hqsym_set_params": "hqsym_runtime.c",
  "hqsym_set_params_f32": "hqsym_runtime.c",
  "hqsym_status_str": "hqsym_runtime.c",
  "hqsym_status_str_f32": "hqsym_runtime.c",
  "hqsym_struct_sizes": "hqsym_runtime.c",
  "hqsym_struct_sizes_f32": "hqsym_runtime.c",
  "hqsym_update": "hqsym_runtime.c",
  "hqsym_update_f32": "hqsym_runtime.c"
 },
 "scope": {
  "hqsym_abi_version": [
   "api/double"
  ],
  "hqsym_abi_version_f32": [
   "api/float32"
  ],
  "hqsym_cf_apply_staged": [
   "cf_update/float32"
  ],
  "hqsym_cf_apply_written": [
   "cf_update/float32"
  ],
  "hqsym_cf_check": [
   "cf_update/float32"
  ],
  "hqsym_cf_defaults": [
   "cf_update/float32"
  ],
  "hqsym_cf_init": [
   "cf_update/float32"
  ],
  "hqsym_cf_param": [
   "cf_update/float32"
  ],
  "hqsym_cf_param_count": [
   "cf_update/float32"
  ],
  "hqsym_cf_param_name": [
   "cf_update/float32"
  ],
  "hqsym_cf_params_written": [
   "cf_update/float32"
  ],
  "hqsym_cf_staging_written": [
   "cf_update/float32"
  ],
  "hqsym_cf_test": [
   "cf_update/float32"
  ],
  "hqsym_cf_update": [
   "cf_update/float32"
  ],
  "hqsym_control_law": [
   "law_eval/double"
  ],
  "hqsym_control_law_f32": [
   "law_eval/float32"
  ],
  "hqsym_control_law_flat": [
   "update/double",
   "update_any/double",
   "update_params/double",
   "update_retuned/double",
   "update_two_steps/double"
  ],
  "hqsym_control_law_flat_f32": [
   "cf_update/float32",
   "update/float32",
   "update_any/float32",
   "update_params/float32",
   "update_retuned/float32",
   "update_two_steps/float32"
  ],
  "hqsym_diagnostics": [
   "diagnostics/double"
  ],
  "hqsym_diagnostics_f32": [
   "diagnostics/float32"
  ],
  "hqsym_init": [
   "init/double",
   "jump_test/double",
   "set_logic/double",
   "set_params/double",
   "update/double",
   "update_any/double",
   "update_params/double",
   "update_retuned/double",
   "update_two_steps/double"
  ],
  "hqsym_init_f32": [
   "cf_update/float32",
   "init/float32",
   "jump_test/float32",
   "set_logic/float32",
   "set_params/float32",
   "update/float32",
   "update_any/float32",
   "update_params/float32",
   "update_retuned/float32",
   "update_two_steps/float32"
  ],
  "hqsym_jump_test": [
   "jump_test/double"
  ],
  "hqsym_jump_test_f32": [
   "jump_test/float32"
  ],
  "hqsym_law_eval": [
   "law_eval/double"
  ],
  "hqsym_law_eval_batch": [
   "law_eval/double"
  ],
  "hqsym_law_eval_batch_f32": [
   "law_eval/float32"
  ],
  "hqsym_law_eval_f32": [
   "law_eval/float32"
  ],
  "hqsym_params_default": [
   "api/double",
   "jump_test/double",
   "set_logic/double",
   "set_params/double",
   "update/double",
   "update_any/double",
   "update_params/double",
   "update_retuned/double",
   "update_two_steps/double"
  ],
  "hqsym_params_default_f32": [
   "api/float32",
   "cf_update/float32",
   "jump_test/float32",
   "set_logic/float32",
   "set_params/float32",
   "update/float32",
   "update_any/float32",
   "update_params/float32",
   "update_retuned/float32",
   "update_two_steps/float32"
  ],
  "hqsym_params_valid": [
   "init/double",
   "jump_test/double",
   "params_valid/double",
   "set_logic/double",
   "set_params/double",
   "update/double",
   "update_any/double",
   "update_params/double",
   "update_retuned/double",
   "update_two_steps/double"
  ],
  "hqsym_params_valid_f32": [
   "cf_update/float32",
   "init/float32",
   "jump_test/float32",
   "params_valid/float32",
   "set_logic/float32",
   "set_params/float32",
   "update/float32",
   "update_any/float32",
   "update_params/float32",
   "update_retuned/float32",
   "update_two_steps/float32"
  ],
  "hqsym_plant_step": [
   "plant_step/double"
  ],
  "hqsym_plant_step_f32": [
   "plant_step/float32"
  ],
  "hqsym_real_size": [
   "api/double"
  ],
  "hqsym_real_size_f32": [
   "api/float32"
  ],
  "hqsym_reset": [
   "init/double",
   "jump_test/double",
   "set_logic/double",
   "set_params/double",
   "update/double",
   "update_any/double",
   "update_params/double",
   "update_retuned/double",
   "update_two_steps/double"
  ],
  "hqsym_reset_f32": [
   "cf_update/float32",
   "init/float32",
   "jump_test/float32",
   "set_logic/float32",
   "set_params/float32",
   "update/float32",
   "update_any/float32",
   "update_params/float32",
   "update_retuned/float32",
   "update_two_steps/float32"
  ],
  "hqsym_set_logic": [
   "set_logic/double"
  ],
  "hqsym_set_logic_f32": [
   "cf_update/float32",
   "set_logic/float32"
  ],
  "hqsym_set_params": [
   "set_params/double"
  ],
  "hqsym_set_params_f32": [
   "cf_update/float32",
   "set_params/float32"
  ],
  "hqsym_status_str": [
   "api/double"
  ],
  "hqsym_status_str_f32": [
   "api/float32"
  ],
  "hqsym_struct_sizes": [
   "api/double"
  ],
  "hqsym_struct_sizes_f32": [
   "api/float32"
  ],
  "hqsym_update": [
   "update/double",
   "update_any/double",
   "update_params/double",
   "update_retuned/double",
   "update_two_steps/double"
  ],
  "hqsym_update_f32": [
   "cf_update/float32",
   "update/float32",
   "update_any/float32",
   "update_params/float32",
   "update_retuned/float32",
   "update_two_steps/float32"
  ]
 }
}
""")
DESIGN: str = RECORD["design"]
ADMITS: dict[str, str] = RECORD["admits"]
COVERAGE: dict[str, float] = RECORD["coverage"]
SCOPE: dict[str, list[str]] = RECORD["scope"]
FILES: dict[str, str] = RECORD["files"]
ENTRIES: list[str] = RECORD["entries"]
