"""Adaptive recurrent neural network with parametric bias (thesis Ch. 5).

Stable API (used by the brick categorisation experiments):

    from agent.rnnpb import RNNPB, RNNPBConfig

    net = RNNPB(RNNPBConfig(n_input=2, n_hidden=24, n_pb=2, convergence_mse=1e-6), seed=0)
    result = net.train(prototypes, max_epochs=100_000)   # (S, T, I) -> TrainResult
    result.steps, result.converged, result.pb            # (S, B) PB per stored sequence
    net.stored_pb                                         # same, after training / loading
    rec = net.recognize(sequence)                         # (T, I); continuous: starts where the
    rec.pb, rec.steps, rec.history, rec.converged         #   last recognition ended (Sec. 5.4.2)
    batch = net.recognize_many(sequences)                 # (S, T, I) independent, from PB = 0
    batch.pb, batch.steps, batch.converged                # (S, B), (S,), (S,)
    net.generate(pb, steps, first_input)                  # closed loop, PB clamped -> (steps, I)
    net.retrieve(index, steps)                            # a stored sequence, regenerated
    net.denoise(noisy)                                    # -> DenoiseResult(index, recognized_pb,
                                                          #    distance, sequence) (clean, regenerated)
    net.imagine(pb, steps)                                # sensations expected for a PB
    net.state_dict() / net.load_state_dict(state)         # numpy arrays only (safetensors-ready)

Arrays: a sequence is (T, I) float, samples in time order; the output at t predicts input t+1.
PB values lie in (-1.7159, 1.7159) (Eq. 5.2 with Eq. 5.7). `RNNPBConfig(adaptive=False)` gives
the classical RNNPB. What a "step" counts is defined in training.py and docs/rnnpb.md.
Batched training of many independent networks: `training.train_ensemble`.
"""

from .config import RNNPBConfig
from .model import RNNPB, DenoiseResult, RecognitionResult, TrainResult
from .network import ParamLayout, activation
from .recognition import BatchRecognition
from .training import EnsembleResult, train_ensemble

__all__ = [
    "RNNPB",
    "RNNPBConfig",
    "TrainResult",
    "RecognitionResult",
    "BatchRecognition",
    "DenoiseResult",
    "EnsembleResult",
    "ParamLayout",
    "activation",
    "train_ensemble",
]
