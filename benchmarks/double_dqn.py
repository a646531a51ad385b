"""Double DQN (van Hasselt, Guez and Silver, AAAI 2016) on stable-baselines3's DQN.

SB3's DQN bootstraps with ``max_a Q_target(s', a)``; Double DQN picks the action with the online
network and evaluates it with the target network,

    y = r + (1 - done) * gamma^n * Q_target(s', argmax_a Q_online(s', a)),

which removes the max operator's upward bias. On ``overtake-v0`` plain DQN settled, in two of
three seeds, into driving on in the passing lane behind slower traffic long after passing the
front vehicle (time-outs): a state it revisits without end, whose bootstrapped values (all
actions ~2.5) exceeded every return the env can pay (<= ~2.4), so returning to the lane for the
success bonus looked worse. Only the training update differs: a saved ``DoubleDQN`` loads and
predicts as an ordinary ``stable_baselines3.DQN``.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3 import DQN
from torch.nn import functional as F

__all__ = ["DoubleDQN"]


class DoubleDQN(DQN):
    """SB3 ``DQN`` whose TD target is the Double DQN one (:meth:`td_target`)."""

    def td_target(self, rewards: th.Tensor, dones: th.Tensor, discounts: th.Tensor | float,
                  next_observations: th.Tensor) -> th.Tensor:
        """``r + (1 - done) * discount * Q_target(s', argmax_a Q_online(s', a))``, shape (batch, 1)."""
        with th.no_grad():
            next_actions = self.q_net(next_observations).argmax(dim=1, keepdim=True)
            next_q_values = th.gather(self.q_net_target(next_observations), dim=1, index=next_actions)
            return rewards + (1 - dones) * discounts * next_q_values

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's ``DQN.train`` (Huber loss, gradient clipping, lr schedule, logging) with
        :meth:`td_target` in place of the max over the target network."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            target_q_values = self.td_target(replay_data.rewards, replay_data.dones, discounts,
                                             replay_data.next_observations)
            current_q_values = th.gather(self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long())
            loss = F.smooth_l1_loss(current_q_values, target_q_values)
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
