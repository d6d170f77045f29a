"""The appearance channel: the Unexpected Obstacle Network (UON) and its stixels (paper §III-A).

Modules (pure functions apart from transport):
  labels      Lost and Found label ids -> UON class indices (free space, obstacle, background)
  nets        the networks (torch): ``fast`` encoder-decoder (default) and the paper's FCN-GoogLeNet
  data        training frames in memory, obstacle-centred crops, augmentation
  train       training loop, validation, checkpoints, ONNX export of the best checkpoint
  export      ONNX export (softmax inside, dynamic size) and the torch/onnxruntime parity check
  inference   onnxruntime model, heat-map resizing and quantisation, model validation (hot swap)
  stixels     UON stixels from the argmax image (Algorithm 1)
  pipeline    heat map + stixels of one frame in input pixels (node and offline tools)
  step        the node's two steps (frame -> heat map, heat map + disparity -> stixels), also run offline
  node        the ``uon`` process on the bus
  metrics     pixel IoU / AP and object-level counts for validation
  evaluate    quick evaluation of a model on a split (model card figures)
  bench       ``lostcargo bench uon``
Only train, export and nets import torch.
"""
