# The contract's example mission, plus a stationary arm, an XOR choice, inline
# coordinates, the leaf shorthand and a `by` entry keyed by robot id.
name: tiny
robots:
  - {id: ugv-1, type: ugv, start: depot, end: depot, speed_mps: 0.5, power_w: 30}
  - {id: ugv-2, type: ugv, start: [1, 1], speed_mps: 1.0, power_w: 20}
  - {id: arm-1, type: arm, start: ws, speed_mps: 0, power_w: 100}
locations:
  depot: [0, 0]
  ws: [2, 0]
tree:
  id: mission
  q: AND
  children:
    - {action: move-1}
    - id: process
      q: XOR
      children:
        - weld                       # leaf shorthand
        - weld-mobile
    - scan
actions:
  - id: move-1
    at: depot
    to: ws
    quality: 1
    by:
      ugv: {duration_s: 4, cost_kj: 0.12}
      ugv-2: {duration_s: 6, cost_kj: 0.3}   # robot id wins over the type entry
  - {id: weld, at: ws, by: {arm: {duration_s: 10, cost_kj: 1.0}}}
  - {id: weld-mobile, at: ws, by: {ugv: {duration_s: 30, cost_kj: 0.5}}}
  - {id: scan, at: [2, 2], by: {ugv: {duration_s: 5, cost_kj: 0.1}}}
criteria: {makespan: 0.5, cost: 0.5}
precedence:
  - [move-1, process]
