kagura: 1
name: farm_toy
description: a shared model, one number read per instance, a prediction and a JSON file per instance
params:
  input: {default: "", doc: "text file holding the instance's number"}
  seed: 7
  train_s: {default: 0.2, doc: "seconds the shared node spends"}
  predict_s: {default: 0.2, doc: "seconds each prediction spends"}
nodes:
  model: {type: farmtest.train, params: {seed: "${seed}", work_s: "${train_s}"}}
  value: {type: farmtest.read_value, params: {path: "${input}"}}
  pred:  {type: farmtest.predict, inputs: {model: model.model, x: value.value}, params: {sleep_s: "${predict_s}"}}
  write: {type: farmtest.write, inputs: {value: pred.value}, params: {path: result.json}}
outputs:
  prediction: pred.value
  file: write.file
