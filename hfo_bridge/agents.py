"""The agent's methods driven step by step from Python against real HFO.

Each agent has `act(obs, features) -> action`, `observe(obs, action, reward, next_obs,
terminated, truncated, done, key)`, `summary()` (what a trial's record adds; called when a
trial ends, and on a try a server death cut short, whose record is dropped) and `warmup()`,
which compiles everything before a server starts (HFO's client declares the server down after 5
s without a message, so no step may wait on a compilation). They use the core's own jitted
pieces: `dqn.greedy`, `dqn.act`, `beliefs.update_beliefs`, the replay buffer and `loop.learn`
(the surrogate loop's gate and updates), and `transfer.transfer_knowledge` for OTLPP.
HFO gives no true final state of a trial, so beliefs skip the pair that ends one, and the
learner stores it with the next trial's first state (terminal transitions do not bootstrap).
The learners' `state()` is every array they carry between steps, so that a run can checkpoint
them and a resumed run `restore` them (validation's --resume).
"""

import collections
import functools

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import beliefs as beliefs_lib
from otlpp_jax import dqn, loop, replay, task, transfer
from surrogate import defense_view, team_view

METHODS = ("policy", "plastic", "otlpp", "scratch")
BALL_XY = (
    task.SELECTED_FEATURE_NAMES.index("ball_x"),
    task.SELECTED_FEATURE_NAMES.index("ball_y"),
)


def numpy_greedy(params):
    """`dqn.greedy` over `params` as a NumPy function of one observation: at batch 1 a JAX
    dispatch costs more than the matmuls, and every microsecond here delays the server. Each
    layer writes (matmul, bias, ReLU) in place into its own preallocated float32 buffer, so a
    decision allocates nothing. The weights are copied: a learner's are donated to its next
    update, which may write over them."""
    layers = [
        (np.array(layer["kernel"], np.float32), np.array(layer["bias"], np.float32))
        for layer in params
    ]
    outputs = [np.empty(bias.shape, np.float32) for _, bias in layers]
    hidden = list(zip(layers[:-1], outputs[:-1], strict=True))
    (last_kernel, last_bias), logits = layers[-1], outputs[-1]

    def greedy(obs):
        x = np.asarray(obs, np.float32)
        for (kernel, bias), out in hidden:
            np.matmul(x, kernel, out=out)
            np.add(out, bias, out=out)
            np.maximum(out, 0.0, out=out)
            x = out
        np.matmul(x, last_kernel, out=logits)
        np.add(logits, last_bias, out=logits)
        return int(logits.argmax())

    return greedy


@functools.partial(jax.jit, static_argnames=("eta", "sigma"))
def _update_beliefs(beliefs, team_models, obs, next_obs, eta, sigma):
    return beliefs_lib.update_beliefs(beliefs, team_models, obs, next_obs, eta=eta, sigma=sigma)


EXPLORATION_BLOCK = 256  # decisions whose exploration draws one dispatch makes


@functools.partial(jax.jit, static_argnames="config")
def _exploration_block(key, block, config):
    """Decisions block * B .. block * B + B - 1's epsilon-greedy draws (B =
    EXPLORATION_BLOCK): `dqn.exploration` on `key` folded with each decision's index, at
    that index's `dqn.epsilon`. One dispatch for B decisions; the greedy part is NumPy's."""
    steps = block * EXPLORATION_BLOCK + jnp.arange(EXPLORATION_BLOCK)

    def draw(step):
        eps = dqn.epsilon(step, config)
        return dqn.exploration(jax.random.fold_in(key, step), eps, (), config.num_actions)

    return jax.vmap(draw)(steps)


@functools.partial(jax.jit, static_argnames="config", donate_argnums=(0, 1))
def _learn(train_state, buffer_state, transitions, key, step, config):
    """Store the `train_frequency` transitions of env steps up to `step`, then `loop.learn`
    (the surrogate's gate and updates): one dispatch for the block."""
    buffer = loop.make_buffer(config)
    for i in range(config.train_frequency):  # a static block: one add each, unrolled
        buffer_state = buffer.add(buffer_state, jax.tree.map(lambda x, i=i: x[i], transitions))
    train_state, loss = loop.learn(train_state, buffer_state, key, step, config)
    return train_state, buffer_state, loss


@functools.partial(jax.jit, static_argnames="policy")
def _function_act(policy, key, step, features):
    return policy(jax.random.fold_in(key, step), features)


def _transition(obs, action, reward, next_obs, terminated):
    """A `replay.Transition` of NumPy values: jit takes them as they are, where `jnp`
    scalars would cost a dispatch each (together more than the DQN update itself)."""
    return replay.Transition(
        obs=np.asarray(obs, np.float32),
        action=np.int32(action),
        reward=np.float32(reward),
        next_obs=np.asarray(next_obs, np.float32),
        terminated=np.bool_(terminated),
    )


@functools.lru_cache(maxsize=8)
def _block_template(num_features, train_frequency):
    example = replay.example_transition(num_features)
    return jax.tree.map(lambda x: np.zeros((train_frequency, *x.shape), x.dtype), example)


def _empty_block(config):
    """Room for the transitions of one `train_frequency` block (NumPy, filled step by step),
    from a cached template: `replay.example_transition`'s jnp zeros cost a dispatch each."""
    template = _block_template(config.num_features, config.train_frequency)
    return jax.tree.map(np.zeros_like, template)


def _dummy(num_features):
    return np.zeros(num_features, np.float32)


class FunctionAgent:
    """A fixed policy of (key, 24 HFO features) -> action, e.g. `surrogate.calibration`'s."""

    def __init__(self, policy, seed=0):
        self.policy, self.key, self.step = policy, jax.random.key(seed), 0

    def act(self, obs, features):
        self.step += 1
        return int(_function_act(self.policy, self.key, self.step, features))

    def warmup(self):
        _function_act(self.policy, self.key, 0, _dummy(task.NUM_HFO_FEATURES))

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        """A fixed policy learns nothing."""

    def summary(self):
        return {}


class RecordingAgent:
    """Any agent, recording per episode what `surrogate.fidelity` compares: the
    `surrogate.team_view` sums of its in-trial transitions, the `surrogate.defense_view` sums
    of their first observations, how often each action was chosen, and where the ball was
    when the trial ended (metres), all added to the episode's record; with `transitions`,
    the in-trial (s, s') themselves (12 features, 4 decimals: what a team model is fitted
    on, for `surrogate.identification`)."""

    def __init__(self, agent, transitions=False):
        self.agent = agent
        self.transitions = transitions
        self._reset()

    def _reset(self):
        self.states, self.next_states, self.features = [], [], []
        self.acted = collections.deque()  # features of states acted in, not yet observed
        self.actions = np.zeros(task.NUM_ACTIONS, np.int64)
        self.end_ball = None

    def act(self, obs, features):
        self.acted.append(np.asarray(features, np.float32))
        return self.agent.act(obs, features)

    def warmup(self):
        self.agent.warmup()
        obs = _dummy(task.NUM_FEATURES)
        team_view.episode_sums([obs], [obs])
        defense_view.episode_sums([_dummy(task.NUM_HFO_FEATURES)])

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        self.agent.observe(obs, action, reward, next_obs, terminated, truncated, done, key)
        self.actions[int(action)] += 1
        features = self.acted.popleft()  # obs's (the next state may be acted in already)
        if done:
            x, y = (np.asarray(obs)[i] for i in BALL_XY)
            ball = (task.unnormalize(x, *task.X_RANGE), task.unnormalize(y, *task.Y_RANGE))
            self.end_ball = [round(float(v), 3) for v in ball]
        else:
            self.states.append(np.asarray(obs, np.float32))
            self.next_states.append(np.asarray(next_obs, np.float32))
            self.features.append(features)

    def summary(self):
        if self.states:
            view = team_view.episode_sums(self.states, self.next_states)
        else:
            view = [0.0] * team_view.NUM_TERMS
        defence = (
            defense_view.episode_sums(self.features)
            if self.features
            else [0.0] * defense_view.NUM_TERMS
        )
        record = {
            "team_view": [round(v, 5) for v in view],
            "defense_view": [round(v, 5) for v in defence],
            "actions": self.actions.tolist(),
            "end_ball": self.end_ball,
        }
        if self.transitions:
            record["transitions"] = {
                name: np.round(np.reshape(pairs, (-1, task.NUM_FEATURES)), 4).tolist()
                for name, pairs in (("states", self.states), ("next_states", self.next_states))
            }
        self._reset()
        return {**self.agent.summary(), **record}


class PolicyAgent:
    """One fixed policy played greedily (a library entry)."""

    def __init__(self, params):
        self.greedy = numpy_greedy(params)

    def act(self, obs, features):
        return self.greedy(obs)

    def warmup(self):
        """Nothing to compile."""

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        """A fixed policy learns nothing."""

    def summary(self):
        return {}


class PlasticAgent:
    """PLASTIC-Policy (Fig. 1): the greedy action of the argmax-belief library policy,
    beliefs updated on every in-trial (s, s')."""

    phase = "identify"

    def __init__(self, library, eta=beliefs_lib.ETA, sigma=beliefs_lib.SIGMA, beliefs=None):
        self.library = library
        self.eta, self.sigma = eta, sigma
        self.beliefs = (
            beliefs_lib.uniform(len(library)) if beliefs is None else jnp.asarray(beliefs)
        )
        self.policies = [numpy_greedy(library.policy(i)) for i in range(len(library))]

    def act(self, obs, features):
        return self.greedy()(obs)

    def warmup(self):
        obs = _dummy(task.NUM_FEATURES)
        _update_beliefs(self.beliefs, self.library.team_models, obs, obs, self.eta, self.sigma)

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        if not done:
            self.beliefs = _update_beliefs(
                self.beliefs, self.library.team_models, obs, next_obs, self.eta, self.sigma
            )

    def summary(self):
        beliefs = np.asarray(self.beliefs)
        return {
            "beliefs": [round(float(b), 6) for b in beliefs],
            "policy": self.library.names[int(np.argmax(beliefs))],
        }

    def state(self):
        """What PLASTIC carries between trials: its beliefs (for a run's checkpoints)."""
        return {"beliefs": jnp.asarray(self.beliefs)}

    def state_shape(self, phase):
        return jax.eval_shape(self.state)

    def restore(self, state):
        self.beliefs = state["beliefs"]
        return self

    def greedy(self):
        """The argmax-belief policy's greedy action, beliefs as they stand (a snapshot)."""
        return self.policies[int(beliefs_lib.select_policy(self.beliefs))]


class LearnerAgent:
    """Online DQN (epsilon-greedy, replay, `loop.learn`) from `params` or a fresh init.

    Transitions wait in `pending` until a `train_frequency` block is full, then go to
    replay and `gradient_steps` updates in one call: the surrogate loop's schedule."""

    phase = "learn"

    def __init__(self, key, config, params=None):
        init_key, self.key = jax.random.split(key)
        self.config = config
        self.train_state = dqn.init(init_key, config, params)
        self.buffer_state = loop.make_buffer(config).init(
            replay.example_transition(config.num_features)
        )
        self.pending = _empty_block(config)  # this block's transitions so far
        self.step = 0
        self.decisions = 0  # actions chosen (one ahead of `step` inside a trial)
        self._draws = self._greedy = None

    def act(self, obs, features):
        """Epsilon-greedy as `dqn.act`, in NumPy between updates: a jitted call a decision
        cost more than the update (its draws come a block at a time, its network is copied
        once per update)."""
        block, index = divmod(self.decisions, EXPLORATION_BLOCK)
        if self._draws is None or self._draws[0] != block:
            explore, random_action = _exploration_block(self.key, block, self.config)
            self._draws = (block, np.asarray(explore), np.asarray(random_action))
        self.decisions += 1
        if self._draws[1][index]:
            return int(self._draws[2][index])
        if self._greedy is None:
            self._greedy = numpy_greedy(self.train_state.params)
        return self._greedy(obs)

    def warmup(self):
        """Compile acting and learning on copies (learning donates its inputs)."""
        _exploration_block(self.key, 0, self.config)
        copies = jax.tree.map(jnp.copy, (self.train_state, self.buffer_state))
        block = _empty_block(self.config)
        jax.block_until_ready(_learn(*copies, block, self.key, 0, self.config))

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        index = self.step % self.config.train_frequency
        transition = _transition(obs, action, reward, next_obs, terminated)
        for stored, value in zip(
            jax.tree.leaves(self.pending), jax.tree.leaves(transition), strict=True
        ):
            stored[index] = value
        if index == self.config.train_frequency - 1:
            self._greedy = None  # the network is about to change
            self.train_state, self.buffer_state, _ = _learn(
                self.train_state, self.buffer_state, self.pending, key, self.step, self.config
            )
            self.pending = _empty_block(self.config)  # the call may still read the last one
        self.step += 1

    def summary(self):
        return {"env_steps": self.step, "updates": int(self.train_state.update_step)}

    def greedy(self):
        """The greedy action of the network as it stands (a snapshot of it, not exploring)."""
        return numpy_greedy(self.train_state.params)

    def state(self):
        """What the learner carries between steps: train state (params, target params, Adam
        state), replay buffer, the block's pending transitions, exploration key and step
        counter."""
        return {
            "train_state": self.train_state,
            "buffer_state": self.buffer_state,
            "pending": jax.tree.map(np.copy, self.pending),  # a snapshot, not the live block
            "key": jax.random.key_data(self.key),
            "step": jnp.int32(self.step),
        }

    def state_shape(self, phase):
        """The abstract tree of `state()` (a restore's target)."""
        return jax.eval_shape(self.state)

    def restore(self, state):
        """Continue from a `state()` saved earlier."""
        self.train_state, self.buffer_state = state["train_state"], state["buffer_state"]
        self.pending = jax.tree.map(np.array, state["pending"])  # writable NumPy
        self.key = jax.random.wrap_key_data(state["key"])
        self.step = self.decisions = int(state["step"])  # saved between trials: equal
        self._draws = self._greedy = None
        return self


class OTLPPAgent:
    """OTLPP (Fig. 3): PLASTIC-Policy for `identify_games` trials, then transfer the
    identified policy's layers into a learner and keep learning online."""

    def __init__(self, key, library, config, identify_games=25, num_layers=None):
        self.key, self.library, self.config = key, library, config
        self.identify_games, self.num_layers = identify_games, num_layers
        self.plastic = PlasticAgent(library)
        self.learner = None
        self.games = 0

    def act(self, obs, features):
        return (self.learner or self.plastic).act(obs, features)

    def warmup(self):
        """Compile identification, and the learner the transfer will build mid-run."""
        self.plastic.warmup()
        LearnerAgent(self.key, self.config, self.library.policy(0)).warmup()

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        (self.learner or self.plastic).observe(
            obs, action, reward, next_obs, terminated, truncated, done, key
        )
        self.games += int(done)
        if self.learner is None and self.games >= self.identify_games:
            self.learner = self._transfer()

    def _transfer(self):
        """A learner from the argmax-belief policy's layers (Fig. 2)."""
        chosen = int(np.argmax(np.asarray(self.plastic.beliefs)))
        init_key, learn_key = jax.random.split(self.key)
        fresh = dqn.init_params(init_key, self.config)
        params = transfer.transfer_knowledge(self.library.policy(chosen), fresh, self.num_layers)
        return LearnerAgent(learn_key, self.config, params)

    def greedy(self):
        """A snapshot: the learner's greedy action once transferred, PLASTIC's until then."""
        return (self.learner or self.plastic).greedy()

    @property
    def phase(self):
        return "identify" if self.learner is None else "learn"

    def state(self):
        """Beliefs and games played; the learner's state once identification is over."""
        state = {"beliefs": jnp.asarray(self.plastic.beliefs), "games": jnp.int32(self.games)}
        if self.learner is not None:
            state["learner"] = self.learner.state()
        return state

    def state_shape(self, phase):
        """The abstract tree of `state()` in `phase` ("identify" or "learn")."""
        shape = jax.eval_shape(self.state)
        if phase == "learn" and "learner" not in shape:
            shape["learner"] = jax.eval_shape(lambda: LearnerAgent(self.key, self.config).state())
        return shape

    def restore(self, state):
        """Continue from a `state()` saved earlier."""
        self.plastic.beliefs, self.games = state["beliefs"], int(state["games"])
        if "learner" in state:
            self.learner = LearnerAgent(self.key, self.config).restore(state["learner"])
        return self

    def summary(self):
        phase = {"phase": self.phase}
        return {
            **phase,
            **self.plastic.summary(),
            **(self.learner.summary() if self.learner else {}),
        }


class SnapshotAgent:
    """A learning agent (PLASTIC, OTLPP or from scratch) whose stream of trials interleaves
    learning episodes with snapshot games (the paper's evaluation, Sec. 5: the network as it
    stands, played greedily, learning nothing). `schedule[i]` is trial i's kind, "learn" or
    "snapshot"; `begin(i)` before each trial. Everything else is the agent's own."""

    def __init__(self, agent, schedule):
        self.agent, self.schedule = agent, schedule
        self.snapshot = None

    def begin(self, index):
        self.snapshot = self.agent.greedy() if self.schedule[index] == "snapshot" else None

    def act(self, obs, features):
        return self.agent.act(obs, features) if self.snapshot is None else self.snapshot(obs)

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        if self.snapshot is None:
            self.agent.observe(obs, action, reward, next_obs, terminated, truncated, done, key)

    def warmup(self):
        self.agent.warmup()

    def summary(self):
        kind = "learn" if self.snapshot is None else "snapshot"
        return {"kind": kind, **self.agent.summary()}

    @property
    def phase(self):
        return self.agent.phase

    def state(self):
        return self.agent.state()

    def state_shape(self, phase):
        return self.agent.state_shape(phase)

    def restore(self, state):
        self.agent.restore(state)
        return self
