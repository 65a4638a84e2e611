"""A speaker: writes an R2R instruction for a path (Fried et al., NeurIPS 2018; the
back-translation of R2R-EnvDrop, Tan et al., NAACL 2019), in Flax NNX.

* What it reads (`lrxr.speaker.paths`): per move of the path, the follower's own candidate
  feature of that move (the view facing the next viewpoint, image or geometric, with the angle
  features of its direction), gathered by walking `lrxr.env` along the path.
* Encoder (`PathEncoder`): a bidirectional LSTM over those `[S, F + A]` features, `H / 2` units
  per direction; the decoder starts from `tanh(W [h_fwd; h_bwd])`, `[c_fwd; c_bwd]`.
* Decoder (`InstructionDecoder`): per token, an LSTM over `[E y_{t-1}; o_{t-1}]`, dot-product
  attention of `W_q h_t` over the encoder states, `o_t = tanh(W_o [h_t; ctx_t])` and word logits
  `W_v o_t` over the follower's vocabulary (`lrxr.data.vocab`, `<bos>` / `<eos>` included).
* Training (`lrxr.speaker.training`): teacher-forced masked cross-entropy, Adam, jitted chunks
  of `lax.scan`ned updates sampled on the device, orbax checkpoints (`lrxr.checkpoint`) and a
  JSON Lines log (`lrxr.metrics_log`), resumable.
* Decoding (`decode`): greedy or sampled, one jitted `lax.scan` over token positions for a
  whole batch, each row stopping at its `<eos>`.
* Quality (`lrxr.speaker.quality`): corpus BLEU-4 (sacrebleu) against every reference of a
  path, and the perplexity of the references; `lrxr.speaker.follower_check`: a trained
  follower's SR on the speaker's instructions beside its SR on the human ones.
* Augmentation (`lrxr.speaker.augment`): shortest paths of 4-6 edges sampled in the training
  scans, deduplicated against R2R train, labelled by sampled decoding, written as an R2R file.

Modules are unbatched like the follower's; `init_speaker` splits once into `(graphdef,
params)` and every function re-merges inside its `jit`.
"""

from lrxr.speaker.config import SpeakerConfig
from lrxr.speaker.functional import (
    NEVER_WRITTEN,
    Decoded,
    DecodeMode,
    decode,
    decode_episode,
    init_speaker,
    sequence_nll,
    speaker_loss,
    teacher_forcing,
)
from lrxr.speaker.modules import (
    DecoderCarry,
    InstructionDecoder,
    PathEncoder,
    Speaker,
    SpeakerState,
)
from lrxr.speaker.paths import (
    PathBatch,
    action_features,
    path_batch,
    path_features,
    path_features_episode,
)

__all__ = [
    "NEVER_WRITTEN",
    "DecodeMode",
    "Decoded",
    "DecoderCarry",
    "InstructionDecoder",
    "PathBatch",
    "PathEncoder",
    "Speaker",
    "SpeakerConfig",
    "SpeakerState",
    "action_features",
    "decode",
    "decode_episode",
    "init_speaker",
    "path_batch",
    "path_features",
    "path_features_episode",
    "sequence_nll",
    "speaker_loss",
    "teacher_forcing",
]
