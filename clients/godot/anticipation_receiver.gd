# Reads python -m stream run ... --osc-out HOST:PORT --osc-layout floats (Godot 3).
#
#   var receiver = preload("res://anticipation_receiver.gd").new()
#   receiver.listen(9000)
#   receiver.poll()  # each frame, e.g. in _process; then receiver.names[c], receiver.values[c]
#
# /anticipation/info names the channels (values has their count once it came); /anticipation/floats carries a
# frame's channels, in parts of at most 4096 bytes: `frame_received(index, time_s)` is emitted when every part of
# a frame came, `values` then holding it. A missing sample is NaN. Other messages (plans, stats) and datagrams
# that are not of the layout are skipped.
extends Reference

signal frame_received(index, time_s)

var kind := ""  # "weights" or "points"
var units := ""
var fps := 0.0
var lookahead := 0  # frames
var names := PoolStringArray()
var values := PoolRealArray()  # float32, as the wire carries them
var _udp := PacketPeerUDP.new()
var _index := -1  # the frame whose parts are coming
var _parts_seen := {}  # the parts of that frame come so far (a part sent twice counts once)

const MAX_VALUES := 65536  # a frame's floats at most (5023 points are 15069): a datagram cannot make it allocate more
const MAX_PARTS := 4096
# Bytes of received datagrams Godot's PacketPeerUDP keeps between two polls (its own ring, filled from the socket
# as it polls): the default (64 KB) holds about 200 frames of 52 weights, which a replay sent with --fast fills in a
# fraction of a second while the engine is busy.
const RECEIVE_BUFFER := 1 << 22


func listen(port: int, address := "*", buffer := RECEIVE_BUFFER) -> int:
	# Binds the UDP port (address "*": every interface, "127.0.0.1": this machine only) with a receive buffer of
	# `buffer` bytes; OK or an error.
	return _udp.listen(port, address, buffer)


func close() -> void:
	_udp.close()


func poll() -> int:
	# Reads every datagram that came; returns how many frames it completed.
	var frames := 0
	while _udp.get_available_packet_count() > 0:
		frames += _read(_udp.get_packet())
	return frames


func _read(packet: PoolByteArray) -> int:
	var buf := StreamPeerBuffer.new()
	buf.big_endian = true
	buf.data_array = packet
	var address := _string(buf)
	var tags := _string(buf)
	if address == "/anticipation/floats" and tags.begins_with(",ifiii"):
		return _read_floats(buf, tags.length() - 6)
	if address == "/anticipation/info" and tags.begins_with(",ssfiiiii"):
		_read_info(buf, tags.length() - 9)
	return 0


func _read_floats(buf: StreamPeerBuffer, n: int) -> int:
	if buf.get_size() - buf.get_position() != 20 + 4 * n:
		return 0
	var index := buf.get_32()
	var time_s := buf.get_float()
	var part := buf.get_32()
	var parts := buf.get_32()
	var first := buf.get_32()
	var most := names.size() if names.size() > 0 else MAX_VALUES  # the channels /anticipation/info named
	if first < 0 or part < 0 or part >= parts or parts > MAX_PARTS or first + n > most:
		return 0
	if part == 0 or index != _index:
		_index = index
		_parts_seen = {}
	_parts_seen[part] = true
	if values.size() < first + n:
		values.resize(first + n)
	for i in range(n):
		values[first + i] = buf.get_float()
	if part == parts - 1 and _parts_seen.size() == parts:
		emit_signal("frame_received", index, time_s)
		return 1
	return 0


func _read_info(buf: StreamPeerBuffer, n: int) -> void:
	kind = _string(buf)
	units = _string(buf)
	fps = buf.get_float()
	lookahead = buf.get_32()
	var count := buf.get_32()
	buf.get_32()  # part
	buf.get_32()  # parts
	var first := buf.get_32()
	if count < 0 or count > MAX_VALUES or first < 0 or first + n > count:
		return
	if names.size() != count:
		names.resize(count)
	if values.size() != count:
		values.resize(count)
	for i in range(n):
		names[first + i] = _string(buf)


static func _string(buf: StreamPeerBuffer) -> String:
	# An OSC string at the buffer's position: NUL-terminated, padded to 4 bytes ("" past the end).
	var bytes := buf.data_array
	var start := buf.get_position()
	var end := start
	while end < bytes.size() and bytes[end] != 0:
		end += 1
	if end >= bytes.size():
		buf.seek(bytes.size())
		return ""
	buf.seek(min((end + 4) & ~3, bytes.size()))
	return "" if end == start else bytes.subarray(start, end - 1).get_string_from_utf8()
