"""Checks shared by the tests that read a recording back."""

import jsonschema


def assert_messages_match_their_schemas(recording) -> None:
    """Every message of ``recording`` valid against its channel's JSON schema; each schema
    (one object per channel) checked and compiled once, where ``jsonschema.validate`` does
    both for every message."""
    validators = {}
    for message in recording.messages:
        key = id(message.schema)
        validator = validators.get(key)
        if validator is None:
            cls = jsonschema.validators.validator_for(message.schema)
            cls.check_schema(message.schema)
            validator = validators[key] = cls(message.schema)
        error = jsonschema.exceptions.best_match(validator.iter_errors(message.data))
        assert error is None, f"{message.topic}: {error.message}"
