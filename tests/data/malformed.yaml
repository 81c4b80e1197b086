name: broken
robots:
  - {id: r1, type: ugv, start: depot
locations: {depot: [0, 0]}
