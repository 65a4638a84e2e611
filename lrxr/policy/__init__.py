"""The paper's navigation agent: an RCM-style co-grounding encoder-decoder, in Flax NNX.

Landmark-RxR (He et al., NeurIPS 2021) trains the BabyWalk follower (Zhu et al., ACL 2020), an
RCM-style (Wang et al., CVPR 2019) encoder-decoder with co-grounding attention (Ma et al., ICLR
2019):

* Encoder (`InstructionEncoder`): word embeddings (300-d, optionally GloVe) -> a
  bidirectional LSTM with `hidden / 2` units per direction -> the context `x_{1..T}` `[T, H]`
  and the decoder's initial state `h_0 = tanh(W [h_fwd; h_bwd])`, `c_0 = [c_fwd; c_bwd]`. The
  backward direction starts at each instruction's true last token, never at the padding.
* Decoder step (`CoGroundingDecoder`), given `h_{t-1}`:
  `x~_t = sum_j softmax_j((x_j + PE_j) . W_x h_{t-1}) x_j` (textual attention, sinusoidal
  positional encoding on the keys only), `v~_t = sum_v softmax_v(g(I_v) . W_v h_{t-1}) I_v`
  (visual attention over the 36 views, keys projected by the MLP `g`),
  `h_t, c_t = LSTM([x~_t; v~_t; a_{t-1}], (h_{t-1}, c_{t-1}))` with `a_{t-1}` the feature of
  the previous action (zeros at the first step), and action logits
  `l_{t,k} = g(u_k) . W_a [x~_t; h_t]` over the candidates `u_k`, where STOP's `u_K` is a
  learned feature vector. Masked candidates get `-inf`. `PolicyConfig.project_panorama` and
  `project_candidates` (both True here) switch either attention to the cheaper EnvDrop form
  that dots a query projected to `F + A` with the raw features, skipping `g`, and
  `PolicyConfig.action_embedding = E` (0 here) feeds the LSTM EnvDrop's previous-action input
  instead of `a_{t-1}`: `tanh(W_e a^angle_{t-1})`, an `E`-d embedding of its angle channels.

Departures from the PyTorch original: `g` normalises with LayerNorm where BabyWalk uses
BatchNorm1d (the policy is an unbatched pure function that callers `vmap`, so it has no batch
statistics); the bidirectional encoder is the RCM / EnvDrop one (BabyWalk's own is one-way); and
the visual attention looks at the 36-view panorama (BabyWalk's co-grounding decoder looks at the
navigable candidates only).

Dropout (`PolicyConfig.dropout`, 0.5 as in BabyWalk / EnvDrop) acts in train mode on the word
embeddings, on the context, inside `g`, on the previous-action embedding (if any) and on
`h_t` before the action scorer (the recurrent carry keeps the undropped `h_t`);
`feature_dropout` (0 here, 0.3 in EnvDrop) drops channels of the raw visual features, never the
trailing angle features. Every mask comes from a keyed integer hash (`byte_dropout`), whose rate
is a multiple of 1/256 (0.2 drops 51/256 = 0.199 of the elements, 0.5 exactly half).

Functional interface (`docs/architecture.md`, evaluation and training use it): build with
`graphdef, params = init_policy(key, config)` (`nnx.split` once) and
`policy = make_policy(graphdef, train=...)`; every function re-merges the module from the
explicit `params` inside the caller's `jit` / `vmap` / `lax.scan`. All are unbatched:

* `policy.start(params, tokens [T] int32, length [] int32, key=None) -> PolicyState` encodes an
  instruction (re-initialization calls it again with the suffix instruction). In train mode the
  key (embedding / context dropout) is required.
* `policy.act(params, state, observation, key) -> (state, logits [K + 1])` runs one decoder step;
  the returned state holds the new LSTM carry. In eval mode the key is unused (may be None).
* `policy.update(params, state, observation, action [] int32) -> state` records the action the
  caller chose (greedy, sampled or teacher) from the logits of *that same* observation: it sets
  `state.previous_feature` to that candidate's feature (the learned STOP feature for slot K;
  only its angle channels with `action_embedding`), which the next `act` feeds to the LSTM.
  A rollout step is therefore:

  ```python
      state, logits = policy.act(params, state, obs, key_act)
      action = choose(logits)
      state = policy.update(params, state, obs, action)
  ```

  `Policy` is the shared `lrxr.rollout.Policy` (`update` defaults to the identity for
  policies without action memory); `lrxr.rollout.rollout` already runs exactly this loop.

For inspection, `attention_policy(graphdef)` is the eval-mode policy whose state also keeps the
last step's textual and visual attention, and `attention_rollout` returns them for every step
with the actions taken (`lrxr.policy.inspection`; training never uses it).
"""

from lrxr.policy.config import WALKED_SCALE, PolicyConfig
from lrxr.policy.functional import count_parameters, init_policy, make_policy
from lrxr.policy.inspection import (
    AttentionState,
    AttentionTrace,
    attention_policy,
    attention_rollout,
)
from lrxr.policy.kernels import byte_dropout, hash_bits, masked_softmax, positional_encoding
from lrxr.policy.modules import (
    CoGroundingDecoder,
    Follower,
    InstructionEncoder,
    PolicyState,
    StepOutput,
    VisualMLP,
)

__all__ = [
    "WALKED_SCALE",
    "AttentionState",
    "AttentionTrace",
    "CoGroundingDecoder",
    "Follower",
    "InstructionEncoder",
    "PolicyConfig",
    "PolicyState",
    "StepOutput",
    "VisualMLP",
    "attention_policy",
    "attention_rollout",
    "byte_dropout",
    "count_parameters",
    "hash_bits",
    "init_policy",
    "make_policy",
    "masked_softmax",
    "positional_encoding",
]
