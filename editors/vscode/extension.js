// Starts `automa lsp --stdio` for .hier files; everything else is the server's.
"use strict";

const vscode = require("vscode");
const { LanguageClient } = require("vscode-languageclient/node");

let client;

function activate(context) {
  const config = vscode.workspace.getConfiguration("automa.server");
  const command = config.get("command", "automa");
  const args = config.get("args", ["lsp", "--stdio"]);
  // An executable talks over its stdin and stdout; `--stdio` is in `args`.
  const server = { command, args };
  client = new LanguageClient(
    "automa",
    "automa .hier",
    { run: server, debug: server },
    {
      documentSelector: [
        { scheme: "file", language: "hier" },
        { scheme: "untitled", language: "hier" },
      ],
    }
  );
  context.subscriptions.push(client);
  return client.start();
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate };
