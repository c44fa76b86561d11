"""OpenAI-compatible VLM on the official ``openai`` SDK: OpenAI, DashScope compatible mode, vLLM, Ollama.

One chat-completions call per question. Images travel as base64 data URLs, videos as timestamped
frames (:mod:`tadreamer.backends.vlm.messages`). The reply is constrained with ``response_format``
and always validated locally with the pydantic schema; an invalid reply gets ONE corrective retry
that quotes the failing field paths, then a :class:`ModelReplyError`.

Reliability is the SDK's own: it retries connection errors, timeouts, 408, 409, 429 and 5xx with
exponential backoff and jitter, honouring ``retry-after`` (``max_retries``, ``timeout_s``). This
class adds no second loop; it maps the SDK's typed errors to :class:`BackendError` in one place
(:func:`_backend_error`), so any other 4xx fails fast with the server's message. Resending a chat
completion whose reply was lost is fine, unlike a video submit
(:mod:`tadreamer.backends.video.dashscope`): the call creates nothing, costs a few tokens, and its
answer is validated again, so a resumed run simply asks again.

The key comes from the environment variable named by ``api_key_env`` (default ``OPENAI_API_KEY``),
is handed to the SDK client and nowhere else: not to ``repr``, logs, the cache key or any record.
"""

from __future__ import annotations

import asyncio
import logging
import os
import weakref
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal
from urllib.parse import urlsplit, urlunsplit

from pydantic import BaseModel
from pydantic import ValidationError as PydanticValidationError

from tadreamer.backends.errors import BackendError, ModelReplyError, scrub
from tadreamer.backends.vlm.messages import to_content
from tadreamer.backends.vlm.schema import (
    describe_errors,
    parse_reply,
    schema_instructions,
    schema_name,
    strict_schema,
)
from tadreamer.errors import ConfigError, ValidationError
from tadreamer.imagine.protocols import Part, ReplyT, StructuredReply, Usage

if TYPE_CHECKING:
    import httpx
    from openai import AsyncOpenAI

__all__ = ["DASHSCOPE_COMPATIBLE_URL", "OpenAIVLM", "StructuredOutput"]

log = logging.getLogger(__name__)

#: DashScope's OpenAI-compatible endpoint (China/Beijing region) for Qwen-VL.
DASHSCOPE_COMPATIBLE_URL = "https://dashscope.aliyuncs.com/compatible-mode/v1"

#: How the reply is constrained: a JSON schema (OpenAI, vLLM, Ollama >= 0.5), or only "a JSON
#: object" with the schema in the system prompt (DashScope's Qwen-VL models). "auto" picks
#: json_object for Alibaba Cloud Model Studio hosts (``*.aliyuncs.com``: the DashScope and the
#: workspace ``*.maas.aliyuncs.com`` domains) and json_schema elsewhere.
StructuredOutput = Literal["auto", "json_schema", "json_object"]


class OpenAIVLM:
    """A :class:`tadreamer.imagine.protocols.VisionLanguageModel` behind an OpenAI-compatible endpoint.

    ``base_url=None`` is OpenAI itself. ``temperature``/``max_tokens`` of None leave the server's
    defaults (some reasoning models reject other values). ``http_client`` replaces the SDK's own
    ``httpx.AsyncClient`` (tests script the server with ``httpx.MockTransport``).
    """

    name = "openai"

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        *,
        api_key_env: str = "OPENAI_API_KEY",
        structured_output: StructuredOutput = "auto",
        strict: bool = True,
        temperature: float | None = None,
        max_tokens: int | None = None,
        timeout_s: float = 120.0,
        max_retries: int = 2,
        http_client: httpx.AsyncClient | None = None,
        env: Mapping[str, str] | None = None,
    ) -> None:
        if not model:
            raise ConfigError("the VLM needs a model name (--vlm-model)")
        if structured_output not in ("auto", "json_schema", "json_object"):
            raise ConfigError(
                f"structured_output must be auto, json_schema or json_object, not {structured_output!r}"
            )
        if timeout_s <= 0 or max_retries < 0:
            raise ValidationError(
                f"timeout_s must be > 0 and max_retries >= 0, but got {timeout_s} and {max_retries}"
            )
        env = os.environ if env is None else env
        key = env.get(api_key_env, "")
        if not key:
            raise ConfigError(
                f"the VLM's API key is missing: set the environment variable {api_key_env} "
                "(for a local server that needs no key, any value works, e.g. EMPTY)"
            )
        self.model = model
        self.base_url = base_url
        self.api_key_env = api_key_env
        self.structured_output: Literal["json_schema", "json_object"] = (
            _auto_mode(base_url) if structured_output == "auto" else structured_output
        )
        self.strict = strict
        self.temperature = temperature
        self.max_tokens = max_tokens
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self._key = key
        self._http_client = http_client
        self._bound: tuple[weakref.ref[asyncio.AbstractEventLoop], AsyncOpenAI] | None = None

    def __repr__(self) -> str:
        return (
            f"OpenAIVLM(model={self.model!r}, base_url={self.base_url!r}, key from ${self.api_key_env}, "
            f"structured_output={self.structured_output!r})"
        )

    def cache_identity(self) -> dict[str, Any]:
        """What besides the request determines a reply (for the cache key; no credentials)."""
        return {
            "backend": self.name,
            "model": self.model,
            "base_url": _public_url(self.base_url),
            "structured_output": self.structured_output,
            "strict": self.strict,
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
        }

    # ----------------------------------------------------------------------- the call

    async def structured(
        self, task: str, system: str, parts: Sequence[Part], schema: type[ReplyT], *, seed: int | None = None
    ) -> StructuredReply[ReplyT]:
        """Ask, validate, and on an invalid reply ask once more quoting the validation errors."""
        if self.structured_output == "json_object":
            system = f"{system.rstrip()}\n\n{schema_instructions(schema)}"
        messages: list[dict[str, Any]] = [
            {"role": "system", "content": system},
            {"role": "user", "content": to_content(parts)},
        ]
        usage = Usage()
        text, finish, spent = await self._complete(task, messages, schema, seed)
        usage = usage + spent
        try:
            value = parse_reply(schema, text)
        except PydanticValidationError as first:
            problem = describe_errors(first)
            if finish == "length":
                problem += " (the reply was cut off at the token limit)"
            log.info("%s: %s reply invalid (%s); asking once more", self.model, task, problem)
            messages += [
                {"role": "assistant", "content": text or ""},
                {
                    "role": "user",
                    "content": (
                        f"Your reply does not match the required JSON schema: {problem}. "
                        "Reply again with only the corrected JSON object."
                    ),
                },
            ]
            text, finish, spent = await self._complete(task, messages, schema, seed)
            usage = usage + spent
            try:
                value = parse_reply(schema, text)
            except PydanticValidationError as second:
                raise ModelReplyError(
                    f"{self._where()}: the {task} reply does not match {schema.__name__} after one retry: "
                    f"{describe_errors(second)}"
                ) from None
        return StructuredReply(value=value, usage=usage, raw=text or "")

    async def _complete(
        self, task: str, messages: list[dict[str, Any]], schema: type[BaseModel], seed: int | None
    ) -> tuple[str | None, str | None, Usage]:
        """One chat completion: (content, finish_reason, usage incl. the SDK's retries)."""
        import openai

        request: dict[str, Any] = {
            "model": self.model,
            "messages": messages,
            "response_format": self._response_format(schema),
        }
        if seed is not None:
            request["seed"] = seed
        if self.temperature is not None:
            request["temperature"] = self.temperature
        if self.max_tokens is not None:
            request["max_tokens"] = self.max_tokens
        try:
            raw = await self._client().chat.completions.with_raw_response.create(**request)
            completion = raw.parse()
        except openai.OpenAIError as exc:
            raise self._backend_error(exc, task) from None
        requests = 1 + int(getattr(raw, "retries_taken", 0) or 0)
        spent = _usage(completion, requests)
        if not completion.choices:
            raise ModelReplyError(f"{self._where()}: the {task} reply has no choices")
        choice = completion.choices[0]
        refusal = getattr(choice.message, "refusal", None)
        if refusal:
            raise ModelReplyError(f"{self._where()}: the model refused the {task} request: {refusal}")
        return choice.message.content, choice.finish_reason, spent

    def _response_format(self, schema: type[BaseModel]) -> dict[str, Any]:
        if self.structured_output == "json_object":
            return {"type": "json_object"}
        body = strict_schema(schema) if self.strict else schema.model_json_schema()
        return {
            "type": "json_schema",
            "json_schema": {"name": schema_name(schema), "schema": body, "strict": self.strict},
        }

    def _client(self) -> AsyncOpenAI:
        """One SDK client per event loop (its connection pool belongs to the loop that opened it)."""
        from openai import AsyncOpenAI

        loop = asyncio.get_running_loop()
        if self._bound is not None and self._bound[0]() is loop:
            return self._bound[1]
        client = AsyncOpenAI(
            api_key=self._key,
            base_url=self.base_url,
            timeout=self.timeout_s,
            max_retries=self.max_retries,
            http_client=self._http_client,
        )
        self._bound = (weakref.ref(loop), client)  # a finished loop's client is of no further use
        return client

    # ----------------------------------------------------------------------- errors, in one place

    def _where(self) -> str:
        return f"VLM {self.model} at {_public_url(self.base_url) or 'api.openai.com'}"

    def _backend_error(self, exc: Exception, task: str) -> BackendError:
        """The SDK's typed errors → our one-line BackendError (the key scrubbed from any message)."""
        import openai

        where, tries = self._where(), self.max_retries
        if isinstance(exc, openai.APITimeoutError):
            text = f"{where}: the {task} request timed out after {tries} retries ({self.timeout_s} s each)"
        elif isinstance(exc, openai.APIConnectionError):
            text = f"{where}: cannot connect after {tries} retries: {exc}"
        elif isinstance(exc, openai.AuthenticationError):
            hint = f"check ${self.api_key_env}"
            text = f"{where}: authentication failed (HTTP 401): {_server_message(exc)}; {hint}"
        elif isinstance(exc, openai.APIStatusError):
            status = exc.status_code
            retried = f" after {tries} retries" if status in (408, 409, 429) or status >= 500 else ""
            text = f"{where}: the {task} request failed{retried} (HTTP {status}): {_server_message(exc)}"
        else:
            text = f"{where}: the {task} request failed: {type(exc).__name__}: {exc}"
        return BackendError(scrub(text, self._key))


def _server_message(exc: Any) -> str:
    """The server's own error text: ``error.message`` of the JSON body when there is one."""
    body = getattr(exc, "body", None)
    if isinstance(body, dict):
        inner = body.get("error", body)
        if isinstance(inner, dict) and inner.get("message"):
            code = inner.get("code")
            return f"{inner['message']}" + (f" [{code}]" if code else "")
    return str(getattr(exc, "message", "") or exc)


def _usage(completion: Any, requests: int) -> Usage:
    usage = getattr(completion, "usage", None)
    prompt = int(getattr(usage, "prompt_tokens", 0) or 0) if usage is not None else 0
    answer = int(getattr(usage, "completion_tokens", 0) or 0) if usage is not None else 0
    return Usage(input_tokens=prompt, output_tokens=answer, requests=requests)


def _auto_mode(base_url: str | None) -> Literal["json_schema", "json_object"]:
    """json_object on Alibaba Cloud Model Studio, json_schema elsewhere.

    Model Studio's OpenAI-compatible hosts are the shared DashScope domains
    (``dashscope[-intl|-us].aliyuncs.com``, ``cn-hongkong.dashscope.aliyuncs.com``) and the
    recommended workspace and trial domains (``{WorkspaceId}.{region}.maas.aliyuncs.com``,
    ``trial.{region}.maas.aliyuncs.com``); its docs support strict ``json_schema`` only for some
    text models, so a Qwen-VL call with it would be refused. Every ``*.aliyuncs.com`` host, and
    any host naming "dashscope" (a proxy in front of it), is treated as Model Studio.
    """
    host = ((urlsplit(base_url).hostname or "") if base_url else "").lower().rstrip(".")
    model_studio = "dashscope" in host or host == "aliyuncs.com" or host.endswith(".aliyuncs.com")
    return "json_object" if model_studio else "json_schema"


def _public_url(url: str | None) -> str | None:
    """``url`` without user info, query or fragment (which may carry credentials)."""
    if not url:
        return None
    parts = urlsplit(url)
    host = parts.hostname or ""
    netloc = f"{host}:{parts.port}" if parts.port else host
    return urlunsplit((parts.scheme, netloc, parts.path.rstrip("/"), "", ""))
