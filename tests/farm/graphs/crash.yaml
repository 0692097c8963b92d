kagura: 1
name: farm_crash
description: a node that kills its worker process when the row says so
params:
  x: 1.0
  crash: false
  sleep_s: 0.2
nodes:
  a: {type: core.number, params: {value: "${x}"}}
  c: {type: farmtest.crash_if, inputs: {x: a.value}, params: {crash: "${crash}", sleep_s: "${sleep_s}"}}
outputs:
  value: c.value
