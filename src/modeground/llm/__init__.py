"""Task structure from an LLM: prompts in the paper's format, a robust reply parser,
backends (OpenAI-compatible, Anthropic, recorded), an on-disk reply cache."""
