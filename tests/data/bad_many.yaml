# Every problem here must be reported, not only the first.
name: bad
robots:
  - {id: r1, type: ugv, start: depot, speed_mps: 1}
  - {id: r1, type: ugv, start: nowhere, speed_mps: 1}
locations: {depot: [0, 0]}
tree: {id: m, q: AND, children: [a, b, c, ghost]}
actions:
  - {id: a, at: depot, by: {ugv: {duration_s: 1}}}
  - {id: b, at: attic, by: {ugv: {duration_s: 1}}}
  - {id: c, at: depot, by: {ugv: {duration_s: 1}}}
  - {id: c, at: depot, by: {ugv: {duration_s: 2}}}
precedence: [[a, a], [b, zz]]
