"""The command line: `main` (the parser, `simulate`, `report`), one module per subcommand
(`plant`, `controller`, `up`, `router`, `impair`, `secure`; `client`: send, watch, schema;
`campaign`: campaign, tune, replays) and the options they share (`daemon_options` for the
daemons', `options` for all). Imports run one way: main → subcommands → options."""
