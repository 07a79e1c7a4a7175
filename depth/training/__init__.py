"""Self-supervised depth training, in the units a run is made of; ``depth.train`` is the
command (``simdepth train-depth``) and gives every public name of these modules.

==============  ==========================================================================
module          holds
==============  ==========================================================================
``config``      ``TrainConfig`` (every knob of a run) and the choices its fields take
``schedule``    the datasets, each epoch's sample order, learning rate, distillation ramp
``run_folder``  whether a folder takes a new run or a resume; its ``log.jsonl``
``checkpoints`` ``last.pth`` / ``best.pth`` and a new run's starting weights
``validation``  errors against the val split's exact depth, ``best.pth``'s selection
``health``      a collapsed (saturated) disparity stops the run
``trainer``     ``Trainer``: the setup, then the loop of epochs and steps
==============  ==========================================================================
"""
