kagura: 1
name: hello
description: the engine's smoke test; two numbers summed and written as a table
params:
  a: 1.5
  b: {default: 2.5, doc: "the second number"}
nodes:
  a:   {type: core.number, params: {value: "${a}"}}
  b:   {type: core.number, params: {value: "${b}"}}
  sum: {type: core.sum, inputs: {values: [a.value, b.value]}, params: {scale: 2}, outputs: [value]}
outputs:
  total: sum.value
