"""The browser UI on viser. It draws the latest snapshot of the server loop and turns GUI events into commands;
it never computes control (the loop process does)."""
