#!/bin/sh
# robust10 (restart: pushes near the heel strike, where the paper pushes; the push6 best survived 115 N forward late in a step but fell at 25 N at a heel strike; sigma 0.01 because at 0.03 and 0.015 half the candidates fell in the unperturbed 8-s walk): CMA-ES toward a push-robust default set (issue 10 item 3). Resume: run this script again (it passes --resume
# when a checkpoint exists). Needs the walker code with WalkingCost.push_* (branch robust10 / main after landing).
cd /work/wt/robust10 2>/dev/null || cd /work/main
OUT=/work/runs/robust10/push6h
RES=""; [ -f $OUT/checkpoint.pkl ] && RES="--resume"
exec env PYTHONPATH=$(pwd) nice -n 15 python3 -m walker.cli tune --objective walking $RES \
  --scenario /work/runs/robust10/base_drake_8s.yaml \
  --params balance params.kp_GLU params.kd_GLU params.kp_HFL params.kd_HFL params.kp_HAB params.kd_HAB params.kp_HAD params.kd_HAD step_duration_s double_support_s \
  --bound step_duration_s=0.45,0.65 --bound double_support_s=0,0.1 \
  --bound params.kp_GLU=0.2258,0.9031 --bound params.kd_GLU=0.07008,0.2803 --bound params.kp_HFL=0.08307,0.3323 --bound params.kd_HFL=0.07295,0.2918 --bound params.kp_HAB=1.781,7.126 --bound params.kd_HAB=0.3138,1.255 --bound params.kp_HAD=0.1785,0.7142 --bound params.kd_HAD=0.05672,0.2269 \
  --cost gait_weight=2 --cost speed_weight=100 --cost target_speed_m_s=1.25 --cost end_speed_weight=50 \
  --cost push_trials=6 --cost push_weight=100 --cost push_shortfall_weight=1 --cost 'push_force_fraction=[0.25,0.75]' \
  --cost push_survive_s=3 --cost push_onsets=2 --cost push_delay_max_s=0.1 --cost push_seed=10 \
  --popsize 10 --sigma 0.01 --seed 10 --generations 60 --workers 2 --timeout 1200 --out $OUT
