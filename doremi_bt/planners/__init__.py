"""Language-model planners.

``admissible`` enumerates the steps a task allows, ``prompt`` builds the paper's few-shot prompt
from editable files in ``prompts/``, ``grounding`` maps free text to an admissible step, ``hf``
plans with a local transformers model (``--planner hf:DIR``) and ``openai_chat`` with any
OpenAI-compatible server (``--planner openai:URL --model NAME``). Modules import torch,
transformers and openai only when used. See docs/planners.md.
"""
