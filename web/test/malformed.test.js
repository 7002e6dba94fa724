// The malformed corpus (web/tools/make_corpus.py): every damaged stream the Python decoder
// refuses, decode() rejects with an SmshError of the Python's class (`kind`) and a one-line
// message; the limit cases with DecodeLimitError. Each test is timed (the hang guard).

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { bytes, cases, needsCorpus, TIMEOUT } from './helpers.js';

const api = needsCorpus ? null : await import('../src/index.js');
if (api) await api.loadSmsh();
const MALFORMED = cases('malformed');
const LIMITS = cases('limit');

/** By group (the kind of damage), in corpus order. */
const groups = new Map();
for (const c of MALFORMED) {
  if (!groups.has(c.source)) groups.set(c.source, []);
  groups.get(c.source).push(c);
}

/** What is wrong with the outcome of decoding case `c` (null when it is right). */
async function judge(c, options) {
  let r;
  try {
    r = await api.decode(bytes(c.smsh), options);
  } catch (e) {
    if (!(e instanceof api.SmshError)) return `${c.name}: not an SmshError: ${e}`;
    if (e.kind !== c.error) {
      return `${c.name}: ${e.kind} (${e.message}) where the Python raises ${c.error} (${c.message})`;
    }
    if (typeof e.message !== 'string' || e.message.length === 0 || e.message.includes('\n')) {
      return `${c.name}: not a one-line message: ${JSON.stringify(e.message)}`;
    }
    if (!Number.isInteger(e.status) || e.status < 1 || e.status > 7) {
      return `${c.name}: status ${e.status} for ${e.kind}`;
    }
    return null;
  }
  return `${c.name}: decoded (${r.frameCount} frames) where the Python raises ${c.error} (${c.message})`;
}

test('the malformed corpus covers every stream-defect class', { skip: needsCorpus }, () => {
  const kinds = new Set(MALFORMED.map((c) => c.error));
  for (const k of ['TruncatedStreamError', 'BadMagicError', 'UnsupportedVersionError',
    'ChecksumError', 'CorruptStreamError', 'TrailingBytesError']) {
    assert.ok(kinds.has(k), k);
  }
});

for (const [group, list] of groups) {
  test(`malformed, on this thread: ${group} (${list.length})`, { skip: needsCorpus, timeout: TIMEOUT }, async () => {
    const wrong = [];
    for (const c of list) {
      const bad = await judge(c, { worker: false });
      if (bad) wrong.push(bad);
    }
    assert.deepEqual(wrong, [], `${wrong.length} of ${list.length} wrong:\n${wrong.slice(0, 10).join('\n')}`);
  });
}

test('malformed, through the Worker: the first and last of every group', { skip: needsCorpus, timeout: TIMEOUT }, async () => {
  const wrong = [];
  for (const list of groups.values()) {
    for (const c of new Set([list[0], list.at(-1)])) {
      const bad = await judge(c, {});
      if (bad) wrong.push(bad);
    }
  }
  assert.deepEqual(wrong, []);
});

for (const c of LIMITS) {
  test(`limits: ${c.source}`, { skip: needsCorpus, timeout: TIMEOUT }, async () => {
    assert.equal(await judge(c, { worker: false, limits: c.limits }), null);
    assert.equal(await judge(c, { limits: c.limits }), null);
    // the message names the option that raises the limit, as the Python's does
    await assert.rejects(api.decode(bytes(c.smsh), { worker: false, limits: c.limits }),
      (e) => e.message === c.message);
    // lifted: decodes
    const r = await api.decode(bytes(c.smsh), { worker: false, limits: { unlimited: true } });
    assert.ok(r.positions.length > 0);
  });
}
