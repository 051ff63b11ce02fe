// vfish trigger box firmware: protocol version 1 (see ../PROTOCOL.md).
//
// Fires a camera trigger at a rate set by the host, reports every pulse with its index and a 64-bit
// microsecond box time, and reports edges on two inputs (photodiode, aux). Polls micros() in loop(): on an
// AVR at 16 MHz the pulse jitter is a few microseconds, far below a camera's exposure.
// Boards: Arduino Uno, Nano, Leonardo, Micro, Mega (pins 2 and 3 are interrupt pins on all of them).

#include <Arduino.h>

static const long BAUD = 115200;
static const uint8_t PIN_TRIGGER = 9;
static const uint8_t PIN_IN0 = 2;  // photodiode
static const uint8_t PIN_IN1 = 3;  // aux
static const uint8_t PIN_LED = 13;
static const char FIRMWARE[] = "1.0.0";

// ---- 64-bit clock: micros() wraps every 71.6 minutes -------------------------------------------
static uint32_t clockLast32 = 0;
static uint32_t clockHigh = 0;

static uint64_t now64() {
  uint32_t t = micros();
  if (t < clockLast32) clockHigh++;
  clockLast32 = t;
  return ((uint64_t)clockHigh << 32) | t;
}

// extend a 32-bit micros() value taken within the last 71 minutes to 64 bits
static uint64_t extend64(uint32_t t32) {
  uint64_t now = now64();
  uint32_t back = (uint32_t)now - t32;
  return now - back;
}

static void printU64(char *buf, uint64_t v) {
  char tmp[21];
  int n = 0;
  do { tmp[n++] = '0' + (v % 10); v /= 10; } while (v);
  while (n) *buf++ = tmp[--n];
  *buf = 0;
}

// ---- output lines: never block; count what does not fit -----------------------------------------
static uint32_t lostLines = 0, lostReported = 0;

static void sendLine(const char *line) {
  size_t n = strlen(line) + 1;
  if (Serial.availableForWrite() < (int)n) {
    lostLines++;
    return;
  }
  Serial.print(line);
  Serial.print('\n');
}

// ---- input edges, captured in interrupts -------------------------------------------------------
struct EdgeEvent { uint32_t t; uint8_t channel; uint8_t level; };
static volatile EdgeEvent edges[16];
static volatile uint8_t edgeHead = 0, edgeTail = 0;

static void pushEdge(uint8_t channel, uint8_t pin) {
  uint8_t next = (edgeHead + 1) & 15;
  if (next == edgeTail) { lostLines++; return; }
  edges[edgeHead].t = micros();
  edges[edgeHead].channel = channel;
  edges[edgeHead].level = digitalRead(pin);
  edgeHead = next;
}
static void isrIn0() { pushEdge(0, PIN_IN0); }
static void isrIn1() { pushEdge(1, PIN_IN1); }

// ---- pulses --------------------------------------------------------------------------------------
static bool running = false;
static uint32_t rateMilliHz = 200000;  // 200 Hz
static uint32_t widthUs = 100;
static uint32_t pulseIndex = 0;
static uint64_t nextDueScaled = 0;   // next pulse time in ns (µs * 1000): exact over long runs
static uint64_t pulseHighSince = 0;
static bool pulseHigh = false;

// period in nanoseconds (µs * 1000), exact for rates that divide 1e12
static uint64_t periodNs() { return 1000000000000ULL / rateMilliHz; }

static void firePulse(uint64_t t) {
  digitalWrite(PIN_TRIGGER, HIGH);
  pulseHigh = true;
  pulseHighSince = t;
  char line[40], num[21];
  strcpy(line, "P ");
  printU64(num, pulseIndex);
  strcat(line, num);
  strcat(line, " ");
  printU64(num, t);
  strcat(line, num);
  sendLine(line);
  pulseIndex++;
}

// ---- commands --------------------------------------------------------------------------------------
static char cmd[64];
static uint8_t cmdLen = 0;
static bool cmdOverflow = false;

static bool parseU32(const char *s, uint32_t *out) {
  if (!*s) return false;
  uint64_t v = 0;
  for (; *s; s++) {
    if (*s < '0' || *s > '9') return false;
    v = v * 10 + (*s - '0');
    if (v > 0xFFFFFFFFULL) return false;
  }
  *out = (uint32_t)v;
  return true;
}

static void reply2(const char *a, uint64_t x, uint64_t y, bool two) {
  char line[64], num[21];
  strcpy(line, a);
  printU64(num, x); strcat(line, num);
  if (two) { strcat(line, " "); printU64(num, y); strcat(line, num); }
  Serial.print(line);  // replies are never dropped: they are rare and the host waits for them
  Serial.print('\n');
}

static void handle(char *line, uint64_t t) {
  char *arg = strchr(line, ' ');
  if (arg) *arg++ = 0; else arg = (char *)"";
  uint32_t v;
  if (!strcmp(line, "HELLO")) {
    Serial.print("VFT 1 "); Serial.print(FIRMWARE); Serial.print('\n');
  } else if (!strcmp(line, "PING")) {
    if (parseU32(arg, &v) && v < 1000000UL) reply2("PONG ", v, t, true) ; else Serial.print("ERR bad token\n");
  } else if (!strcmp(line, "RATE")) {
    if (parseU32(arg, &v) && v >= 1 && v <= 10000000UL) {
      rateMilliHz = v;
      reply2("OK RATE ", v, periodNs() / 1000ULL, true);
    } else Serial.print("ERR rate out of range\n");
  } else if (!strcmp(line, "WIDTH")) {
    if (parseU32(arg, &v) && v >= 1 && v <= 10000UL) { widthUs = v; reply2("OK WIDTH ", v, 0, false); }
    else Serial.print("ERR width out of range\n");
  } else if (!strcmp(line, "START")) {
    pulseIndex = 0;
    running = true;
    nextDueScaled = t * 1000ULL + periodNs();
    digitalWrite(PIN_LED, HIGH);
    reply2("OK START ", t, 0, false);
  } else if (!strcmp(line, "STOP")) {
    running = false;
    digitalWrite(PIN_LED, LOW);
    reply2("OK STOP ", pulseIndex, 0, false);
  } else if (!strcmp(line, "STATUS")) {
    char out[96], num[21];
    strcpy(out, "STATUS ");
    strcat(out, running ? "1 " : "0 ");
    printU64(num, rateMilliHz); strcat(out, num); strcat(out, " ");
    printU64(num, pulseIndex); strcat(out, num); strcat(out, " ");
    printU64(num, t); strcat(out, num); strcat(out, " ");
    printU64(num, lostLines); strcat(out, num);
    Serial.print(out); Serial.print('\n');
  } else {
    Serial.print("ERR bad command\n");
  }
}

static void readCommands() {
  while (Serial.available()) {
    char c = Serial.read();
    if (c == '\r') continue;
    if (c == '\n') {
      uint64_t t = now64();  // the PONG time: the moment the whole command is in
      if (cmdOverflow) Serial.print("ERR line too long\n");
      else if (cmdLen) { cmd[cmdLen] = 0; handle(cmd, t); }
      cmdLen = 0;
      cmdOverflow = false;
    } else if (cmdLen < sizeof(cmd) - 1) {
      cmd[cmdLen++] = c;
    } else {
      cmdOverflow = true;
    }
  }
}

void setup() {
  pinMode(PIN_TRIGGER, OUTPUT);
  digitalWrite(PIN_TRIGGER, LOW);
  pinMode(PIN_LED, OUTPUT);
  pinMode(PIN_IN0, INPUT);
  pinMode(PIN_IN1, INPUT_PULLUP);
  attachInterrupt(digitalPinToInterrupt(PIN_IN0), isrIn0, CHANGE);
  attachInterrupt(digitalPinToInterrupt(PIN_IN1), isrIn1, CHANGE);
  Serial.begin(BAUD);
  Serial.print("VFT 1 "); Serial.print(FIRMWARE); Serial.print('\n');  // boot greeting: the host re-syncs
}

void loop() {
  uint64_t t = now64();
  if (running && t * 1000ULL >= nextDueScaled) {
    firePulse(t);
    nextDueScaled += periodNs();
    if (t * 1000ULL >= nextDueScaled) nextDueScaled = t * 1000ULL + periodNs();  // late: re-anchor, no burst
  }
  if (pulseHigh) {
    uint32_t width = widthUs;
    uint32_t maxWidth = (uint32_t)(periodNs() / 2000ULL);
    if (maxWidth && width > maxWidth) width = maxWidth;
    if (t - pulseHighSince >= width) { digitalWrite(PIN_TRIGGER, LOW); pulseHigh = false; }
  }
  while (edgeTail != edgeHead) {
    noInterrupts();
    EdgeEvent e = { edges[edgeTail].t, edges[edgeTail].channel, edges[edgeTail].level };
    edgeTail = (edgeTail + 1) & 15;
    interrupts();
    char line[48], num[21];
    strcpy(line, "E ");
    line[2] = '0' + e.channel; line[3] = ' '; line[4] = '0' + e.level; line[5] = ' '; line[6] = 0;
    printU64(num, extend64(e.t));
    strcat(line, num);
    sendLine(line);
  }
  if (lostLines != lostReported && Serial.availableForWrite() > 16) {
    char line[24], num[21];
    strcpy(line, "L ");
    printU64(num, lostLines - lostReported);
    strcat(line, num);
    Serial.print(line); Serial.print('\n');
    lostReported = lostLines;
  }
  readCommands();
}
